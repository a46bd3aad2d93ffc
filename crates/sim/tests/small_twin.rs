//! The small calibration that `tests/wasm.rs` repeats in the browser: natively it must give
//! exactly these bits too (same seed, same result on every target).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tcpcal_procedure::{Procedure, ProcedureConfig};
use tcpcal_sim::{CellConfig, Driver, RunReport, run};

/// The reduced set-up shared with the wasm test (1024 px sensor, full frames, one pass).
pub fn small() -> (CellConfig, ProcedureConfig) {
    let twin = CellConfig::default_cell(42).with_sensor_px(1024);
    let cfg = ProcedureConfig {
        roi_px: 0,
        base_step_mm: 3.0,
        passes: 1,
        ..ProcedureConfig::default()
    };
    (twin, cfg)
}

/// Runs the small calibration; returns the report and the procedure's final state.
pub fn run_small() -> (RunReport, Procedure) {
    let (twin_cfg, cfg) = small();
    let mut twin = Driver::new(twin_cfg).expect("twin");
    let mut p = Procedure::new(cfg);
    let rep = run(&mut p, &mut twin).expect("driver");
    (rep, p)
}

/// FNV-1a over the JSON of the whole final procedure state (every pose, detection and
/// intermediate solution it kept) and of the report's counters. JSON floats are written
/// shortest-round-trip, so two runs have the same fingerprint only if every float has the
/// same bits.
pub fn fingerprint(rep: &RunReport, p: &Procedure) -> u64 {
    let state = serde_json::to_string(p).expect("state serialises");
    let result = serde_json::to_string(&rep.outcome).expect("outcome serialises");
    let counters = format!(
        "{} {} {:016x}",
        rep.moves,
        rep.images,
        rep.robot_time_s.to_bits()
    );
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in state.bytes().chain(result.bytes()).chain(counters.bytes()) {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// `f64::to_bits` of the TCP X, Y, Z found natively (re-record with `--nocapture` when the
/// vision, sim or procedure algorithms change).
pub const EXPECTED_TCP_BITS: [u64; 3] = [
    4616334686914731780,
    13850242328356665172,
    4640804056424473803,
];

/// [`fingerprint`] of the native run (re-record together with [`EXPECTED_TCP_BITS`]).
///
/// Re-recorded for issue 14's camera base at the image centre: the planar moves are always
/// repeated there, along the viewing ray first, then across the centre to both sides
/// (26 moves; TCP error 0.036 -> 0.018 mm on this small twin). Then once more for the
/// serialised layout only: the centring state no longer carries its unused start offset
/// (TCP bits unchanged; with it the state hashed to 0x4b7d_ab70_8520_a637). Then for the
/// vision's side growth that tells a bend from correlated noise (issue 14, cone30_blur_noise):
/// TCP error 0.017611 -> 0.017608 mm (was 0xa75a_4ae8_cbeb_9162). Then for the serialised
/// layout only (TCP bits unchanged): the procedure keeps where its second stage began (the
/// moves estimate learns its pace) and the result carries the tool axis's 95 % bound (was
/// 0xd3be_b9a4_3d01_dc28). Then for the serialised layout only (TCP bits unchanged): the
/// result carries its reference pose, where a TCP check starts (was 0x56da_e718_cf26_ec4f).
/// Then for the serialised layout only (TCP bits and moves unchanged, issue 26): the outcome
/// lives in the finished phase instead of a field beside it (was 0x330a_3c44_65f7_2e2d).
/// Then for the detector on the light (issue 25; TCP bits and moves unchanged): the tips'
/// sigmas carry the estimated response's edge doubt (was 0xfffd_8ad1_9c58_fa49). Then for
/// the serialised layout only (TCP bits and moves unchanged): the config carries the told
/// camera response, none here (was 0xcaff_bfd8_63b3_beff). Then for issue 29: second-stage
/// views chosen by predicted covariance up to a 0.03 mm target bound, views used where they
/// fall, and the way back to the start pose (26 -> 22 moves, TCP error 0.0176 -> 0.0201 mm
/// on this small twin; was 0x6c0e_ab37_675d_f483), then for the verification turns stopping
/// at the tilt limit (TCP bits and moves unchanged; was 0x45a8_99e0_a22c_2201), then for the
/// tilt limit on the tool's angle to the image plane instead of the turn's (22 moves, TCP
/// error 0.0201 -> 0.0197 mm; was 0xebe4_abca_643a_ca0b), then for one verification turn
/// instead of two (TCP bits unchanged, 22 -> 21 moves; was 0xbde4_5b2d_9858_bd1a), then
/// for the verification view joining the final least squares, the move budget and the
/// arm's accuracy in the config (21 moves, TCP error 0.0197 -> 0.0204 mm; was
/// 0x5aa9_c76f_4b8f_c47f), then for the serialised layout only (TCP bits and moves
/// unchanged, issue 25): the procedure keeps the camera response pooled over its frames
/// (was 0xe3ab_ce63_5252_b510), then for the second stage's turns about the mixed axes up
/// to 60 deg, no turn whose way back is refused, and the axis' bound in the state (21 -> 22
/// moves, TCP error 0.0204 -> 0.0211 mm on this small twin; was 0x1913_d876_3ccb_a4a2), then
/// for the joint tool-axis fit's normal equations summed in row order (the tool's A, B, C
/// in the last bits; natively matrixmultiply's FMA kernels gave other bits than the
/// browser: the wasm test failed; TCP bits unchanged; was 0xca43_bef3_056f_1d5e), then for
/// the setup's views of the fixed point joining the final least squares (issue 29 item 1;
/// 22 moves, TCP error 0.0211 -> 0.0199 mm on this small twin, the browser's TCP bits the
/// same; was 0x1449_bd89_d7b4_0374), then for the serialised layout only (TCP bits and
/// moves unchanged, issue 25): the response pool keeps the gamma it was told and the config
/// the gamma the camera reports, none here (was 0x84d1_cdfe_b6ba_9c5b), then for the
/// estimated response's grouped jackknife (issue 25; TCP bits and moves unchanged, a stored
/// number of the pooled response differs, the state 9031 -> 9033 bytes; was
/// 0xf8df_20c3_104c_a3e1).
pub const EXPECTED_FINGERPRINT: u64 = 0xeef3_d7a3_1b1f_e7d5;

#[cfg_attr(not(target_arch = "wasm32"), test)]
#[allow(dead_code)]
fn small_calibration_gives_the_recorded_bits() {
    let (rep, p) = run_small();
    let r = rep.outcome.as_ref().expect("calibration");
    let bits = [r.tool.x.to_bits(), r.tool.y.to_bits(), r.tool.z.to_bits()];
    let fp = fingerprint(&rep, &p);
    let t = rep.true_tcp_mm;
    let error =
        ((r.tool.x - t.x).powi(2) + (r.tool.y - t.y).powi(2) + (r.tool.z - t.z).powi(2)).sqrt();
    println!(
        "bits {bits:?} fingerprint {fp:#018x} tcp {} {} {} error {error:.4} mm moves {}",
        r.tool.x, r.tool.y, r.tool.z, rep.moves
    );
    assert_eq!(bits, EXPECTED_TCP_BITS);
    assert_eq!(fp, EXPECTED_FINGERPRINT);
}
