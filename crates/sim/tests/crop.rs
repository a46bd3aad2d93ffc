//! Issue 29 item 6: no crop before the pixel scale is known. Issue 14's cell f7 (a flat 2 mm
//! rod, 2448 x 2048 at 0.006 mm/px, blurred) at seed 3706: the procedure cropped 1024 px
//! around the last sample during the first planar moves, a 5 mm move (830 px) put the rod
//! at the crop's side and its corner passed for a cone's apex, 164 px off. Now the first
//! planar moves see whole frames, and the crops afterwards are sized from the scale.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tcpcal_procedure::{Action, Procedure, ProcedureConfig, Request, StepName};
use tcpcal_sim::study::{StudyKind, cell_config_on};
use tcpcal_sim::{CellDesc, Driver};

/// Issue 14's f7 (the same file as `cut_views.rs` uses).
const F7: &str = include_str!("data/f7_flat_2mm.json");

#[test]
fn f7_seed_3706_calibrates_with_whole_frames_until_the_scale_is_known() {
    let base = CellDesc::from_json(F7).unwrap().to_config().unwrap();
    let cfg = cell_config_on(&base, StudyKind::Accuracy, 3706);
    let mut twin = Driver::new(cfg).unwrap();
    let mut p = Procedure::new(ProcedureConfig::default());
    // (step, moves so far, crop side) of every grab.
    let mut grabs = Vec::new();
    let result = loop {
        let req = match p.poll() {
            Action::Request(r) => r.clone(),
            Action::Done(r) => break r.clone(),
            Action::Failed(f) => panic!("f7 seed 3706 failed: {f}"),
            Action::Paused => panic!("paused"),
        };
        if let Request::Grab { roi, .. } = &req {
            grabs.push((p.step(), p.moves(), roi.map(|r| r.width)));
        }
        let obs = twin.execute(&req).unwrap();
        p.handle(obs).unwrap();
    };
    // The start and the three planar moves before the first fit: whole frames.
    let before_fit: Vec<_> = grabs.iter().filter(|g| g.1 <= 3).collect();
    assert!(before_fit.len() >= 4, "{grabs:?}");
    assert!(before_fit.iter().all(|g| g.2.is_none()), "{before_fit:?}");
    // Afterwards a crop holds 6 mm of tool each way at the scale measured (about 0.006
    // mm/px: some 1900 px, where the old fixed 1024 px held 3 mm).
    let [alpha, beta] = result.camera_scale_mm_per_px;
    let least = 0.9 * 12.0 / alpha.max(beta);
    let crops: Vec<usize> = grabs.iter().filter_map(|g| g.2).collect();
    assert!(least > 1600.0, "scale {alpha} {beta}");
    assert!(
        crops.iter().all(|&s| s as f64 >= least),
        "{crops:?} < {least}"
    );
    assert!(
        grabs
            .iter()
            .any(|g| g.0 == StepName::SecondStage && g.2.is_some())
    );
    let t = twin.true_tcp_mm();
    let e = ((result.tool.x - t.x).powi(2)
        + (result.tool.y - t.y).powi(2)
        + (result.tool.z - t.z).powi(2))
    .sqrt();
    assert!(e <= 0.05, "TCP error {e:.4} mm");
}
