//! Timings of the robot model: FK, IK (all solutions), a LIN and a PTP motion check, KRL parse.
//! Run: `cargo bench -p tcpcal-robot`.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use tcpcal_robot::{
    Axes, JointLimits, KukaFrame, MotionCheck, MotionKind, MotionTarget, OpwParameters,
};

/// The arm these tests are written for (the default model).
const KR10: OpwParameters = OpwParameters::KR10_R1100_SIXX;

fn bench(c: &mut Criterion) {
    let q = Axes([10.0, -60.0, 70.0, 20.0, 45.0, -30.0]);
    let pose = KR10.forward(&q);
    let limits = JointLimits::default();
    c.bench_function("fk", |b| b.iter(|| KR10.forward(black_box(&q))));
    c.bench_function("ik_all_solutions", |b| {
        b.iter(|| KR10.inverse_all(black_box(&pose), &q, &limits).unwrap());
    });
    let check = MotionCheck::default();
    let target = MotionTarget::Pose {
        pose: KukaFrame {
            z: pose.z - 100.0,
            ..pose
        },
        configuration: None,
    };
    let tool = KukaFrame::new(4.11, -21.95, 187.58, 0.0, 0.0, 0.0);
    c.bench_function("motion_check_lin_100mm", |b| {
        b.iter(|| {
            check
                .check(
                    &q,
                    black_box(&target),
                    MotionKind::Lin,
                    &KukaFrame::identity(),
                )
                .unwrap()
        });
    });
    c.bench_function("motion_check_ptp_with_tool", |b| {
        b.iter(|| {
            check
                .check(&q, black_box(&target), MotionKind::Ptp, &tool)
                .unwrap()
        });
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
