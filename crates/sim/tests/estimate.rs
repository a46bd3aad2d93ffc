//! Issue 17: "move 11 of about 39": the procedure's estimate of the moves a run takes,
//! learned from its own plan and pace, against what the run really took on the twin.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use tcpcal_procedure::{Action, Procedure, ProcedureConfig};
use tcpcal_sim::CellConfig;
use tcpcal_sim::driver::Driver;

/// (moves done, estimated total) at every move, and the moves the run took.
fn estimates(seed: u64) -> (Vec<(usize, usize)>, usize) {
    let mut p = Procedure::new(ProcedureConfig::default());
    let mut d = Driver::new(CellConfig::default_cell(seed)).unwrap();
    let mut est: Vec<(usize, usize)> = Vec::new();
    for _ in 0..5000 {
        let req = match p.poll() {
            Action::Request(r) => r.clone(),
            Action::Paused => {
                p.resume();
                continue;
            }
            Action::Done(_) => break,
            Action::Failed(f) => panic!("seed {seed}: {f}"),
        };
        let pr = p.progress();
        if est.last().map(|e| e.0) != Some(pr.moves_done) {
            est.push((pr.moves_done, pr.moves_done + pr.moves_left_estimate));
        }
        let obs = d.execute(&req).unwrap();
        let _ = p.handle(obs);
    }
    (est, p.moves())
}

#[test]
fn the_estimate_of_the_moves_is_close_from_the_start_and_closer_as_the_run_goes() {
    for seed in [1, 2] {
        let (est, took) = estimates(seed);
        let off = |e: usize| (e as f64 - took as f64).abs() / took as f64;
        let first = est[0].1;
        assert!(
            off(first) <= 0.2,
            "seed {seed}: the start said about {first} moves, the run took {took}"
        );
        for &(at, total) in est.iter().filter(|e| e.0 >= took / 2) {
            let bar = if at >= 2 * took / 3 { 0.1 } else { 0.15 };
            assert!(
                off(total) <= bar,
                "seed {seed}: at move {at} the page says 'of about {total}', the run took {took}"
            );
        }
    }
}
