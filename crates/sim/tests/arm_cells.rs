//! Issue 29: cells on other arms of `robots/` (`robot.model` in a cell description).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tcpcal_sim::CellDesc;

fn desc(name: &str) -> CellDesc {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../cells")
        .join(name);
    CellDesc::from_json(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn a_cell_names_its_arm_and_starts_within_that_arms_limits() {
    for (file, model) in [
        ("arm_kr6_r900_sixx.json", "kr6_r900_sixx"),
        ("arm_kr16_2.json", "kr16_2"),
    ] {
        let cfg = desc(file).to_config().unwrap();
        let want = tcpcal_robot::RobotModel::builtin(model).unwrap();
        assert_eq!(cfg.robot.kinematics, want.kinematics, "{file}");
        assert_ne!(
            cfg.robot.kinematics,
            tcpcal_robot::RobotModel::default().kinematics,
            "{file}"
        );
        let start = cfg
            .robot
            .inverse(
                &cfg.start_flange,
                &tcpcal_robot::Axes([0.0, -90.0, 90.0, 0.0, 30.0, 0.0]),
            )
            .unwrap();
        assert!(
            cfg.robot.motion_config().limits.contains(&start.axes),
            "{file}"
        );
    }
}

#[test]
fn an_unknown_arm_is_refused_with_the_field_and_the_names() {
    let mut d = desc("arm_kr16_2.json");
    d.robot.model = Some("kr9000".into());
    let e = d.to_config().unwrap_err().to_string();
    assert!(e.contains("robot.model") && e.contains("kr16_2"), "{e}");
}
