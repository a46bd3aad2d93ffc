//! `tcpcal simulate --cell FILE` and `--matrix DIR`: cells described as JSON (see `cells/`),
//! the study on each, one row per cell, and the bar every shipped cell must meet.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;
use tcpcal_sim::study::cell_config_on;
use tcpcal_sim::{Cell, CellConfig, CellDesc, StudyConfig, StudyReport, run_study_with};

/// Largest TCP error a shipped cell may show in any run, mm (issue 14).
pub const MAX_TCP_ERROR_MM: f64 = 0.05;
/// Largest tool-axis angle error a shipped cell may show in any run, degrees (issue 14).
pub const MAX_AXIS_ERROR_DEG: f64 = 0.2;

/// One row of the matrix.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The cell's file, relative to the matrix folder.
    pub name: String,
    /// The cell's description.
    pub description: String,
    /// Why the cell must fail, for cells impossible by design.
    pub impossible_by_design: Option<String>,
    /// Calibrations run.
    pub runs: usize,
    /// Calibrations that gave a result.
    pub successes: usize,
    /// Largest TCP error of the successful runs, mm.
    pub max_tcp_error_mm: Option<f64>,
    /// RMS TCP error of the successful runs, mm.
    pub rms_tcp_error_mm: Option<f64>,
    /// Largest tool-axis angle error of the successful runs, degrees.
    pub max_axis_error_deg: Option<f64>,
    /// Largest real-tip excursion when turning about the TCP found, over the runs, mm
    /// (`StudyRun::tip_excursion_mm`): what the TCP is judged by on an arm with kinematic errors.
    pub max_tip_excursion_mm: Option<f64>,
    /// The same for the true TCP (zero on an arm without kinematic errors), mm.
    pub max_true_tcp_excursion_mm: Option<f64>,
    /// Largest 95 % bound the successful runs claimed for their TCP, mm.
    pub max_bound95_mm: Option<f64>,
    /// Successful runs whose TCP is further from the truth than their own 95 % bound: a
    /// confident wrong number (issue 25).
    pub silently_wrong: usize,
    /// Mean TCP error along the true tool axis over the successful runs, mm (negative:
    /// short of the tip).
    pub mean_along_axis_mm: Option<f64>,
    /// Mean robot moves per calibration.
    pub mean_moves: f64,
    /// Median and largest robot moves of one calibration over the runs (failed ones too).
    pub median_moves: f64,
    /// Largest robot moves of one calibration.
    pub max_moves: usize,
    /// Robot moves of every run, in seed order (for the matrix's median over all runs).
    pub run_moves: Vec<usize>,
    /// Mean frames per calibration.
    pub mean_images: f64,
    /// Mean simulated robot time per calibration, s.
    pub mean_robot_time_s: f64,
    /// Successful runs whose 95 % bound covers their true TCP error.
    pub covered: usize,
    /// The first failure's reason.
    pub first_failure: Option<String>,
    /// True when the arm's kinematic errors move the real tip more than [`MAX_TCP_ERROR_MM`]
    /// even with the true TCP ([`arm_limited`]); the row is then judged by tip stillness.
    pub arm_limited: bool,
    /// True when the cell meets its bar (or, impossible by design, failed with a reason).
    pub pass: bool,
}

/// Reads and checks a cell file.
pub fn load(path: &Path) -> Result<(CellDesc, CellConfig), String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let desc = CellDesc::from_json(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let config = desc
        .to_config()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok((desc, config))
}

/// Writes the cell's first frame at its start pose to `png` and prints where the true tip is.
pub fn snapshot(config: &CellConfig, png: &Path) -> Result<(), String> {
    let mut cell = Cell::new(config.clone()).map_err(|e| e.to_string())?;
    let tcp = cell.true_tcp_base_mm();
    let tip = cell.camera().project(&tcp);
    let image = cell.grab(None);
    let (w, h) = (image.width() as u32, image.height() as u32);
    let buffer = image::GrayImage::from_raw(w, h, image.data().to_vec())
        .ok_or("the frame has an inconsistent size")?;
    buffer
        .save(png)
        .map_err(|e| format!("cannot write {}: {e}", png.display()))?;
    match tip {
        Some((u, v)) => println!(
            "true tip at u {u:.3} px, v {v:.3} px ({}); frame {w} x {h} written to {}",
            if cell.camera().in_image((u, v)) {
                "in view"
            } else {
                "OUT OF VIEW"
            },
            png.display()
        ),
        None => println!(
            "the tip is behind the camera; frame written to {}",
            png.display()
        ),
    }
    match tcpcal_vision::detect(&image) {
        Ok(d) => println!(
            "detected tip u {:.3} px, v {:.3} px (sigma {:.3} px)",
            d.u, d.v, d.sigma_px
        ),
        Err(e) => println!("detection failed: {e}"),
    }
    Ok(())
}

/// True when even the true TCP lets the real tip move more than [`MAX_TCP_ERROR_MM`] in some
/// run's turns under the nominal controller. There the arm, not the TCP, limits the accuracy:
/// no tip measurement separates the tool's geometric TCP from the arm's kinematic errors (a
/// longer flange link is a longer tool, `crates/sim/tests/arm_limits.rs`), so the TCP found is
/// judged by whether it keeps the tip at least as still as the true TCP would, in every run.
pub fn arm_limited(r: &StudyReport) -> bool {
    r.runs
        .iter()
        .filter_map(|x| x.true_tcp_excursion_mm)
        .any(|e| e > MAX_TCP_ERROR_MM)
}

/// True when every run gave a TCP that keeps the real tip at least as still as the true TCP.
fn stiller_than_truth(r: &StudyReport) -> bool {
    r.runs
        .iter()
        .all(|x| match (x.tip_excursion_mm, x.true_tcp_excursion_mm) {
            (Some(ours), Some(truth)) => ours <= truth,
            _ => false,
        })
}

/// The matrix row of a study on a cell.
pub fn row(name: &str, desc: &CellDesc, r: &StudyReport) -> Row {
    let errors: Vec<f64> = r
        .runs
        .iter()
        .filter_map(|x| x.error_mm)
        .map(|e| (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt())
        .collect();
    let axes: Vec<f64> = r.runs.iter().filter_map(|x| x.axis_error_deg).collect();
    let successes = errors.len();
    let max = errors.iter().copied().reduce(f64::max);
    let rms = (successes > 0)
        .then(|| (errors.iter().map(|e| e * e).sum::<f64>() / successes as f64).sqrt());
    let axis = axes.iter().copied().reduce(f64::max);
    let largest = |f: fn(&tcpcal_sim::study::StudyRun) -> Option<f64>| {
        r.runs.iter().filter_map(f).reduce(f64::max)
    };
    let first_failure = r.runs.iter().find_map(|x| x.failure.clone());
    let silently_wrong = r.runs.iter().filter(|x| covers(x) == Some(false)).count();
    let covered = r.runs.iter().filter(|x| covers(x) == Some(true)).count();
    let run_moves: Vec<usize> = r.runs.iter().map(|x| x.moves).collect();
    let along: Vec<f64> = r
        .runs
        .iter()
        .filter_map(|x| x.error_along_axis_mm)
        .collect();
    let mean_along = (!along.is_empty()).then(|| along.iter().sum::<f64>() / along.len() as f64);
    let limited = desc.impossible_by_design.is_none() && arm_limited(r);
    let pass = match &desc.impossible_by_design {
        Some(_) => successes == 0 && first_failure.as_ref().is_some_and(|f| !f.is_empty()),
        None => {
            successes == r.runs.len()
                && axis.is_some_and(|a| a <= MAX_AXIS_ERROR_DEG)
                && if limited {
                    stiller_than_truth(r)
                } else {
                    max.is_some_and(|m| m <= MAX_TCP_ERROR_MM)
                }
        }
    };
    Row {
        name: name.to_string(),
        description: desc.description.clone(),
        impossible_by_design: desc.impossible_by_design.clone(),
        runs: r.runs.len(),
        successes,
        max_tcp_error_mm: max,
        rms_tcp_error_mm: rms,
        max_axis_error_deg: axis,
        max_tip_excursion_mm: largest(|x| x.tip_excursion_mm),
        max_true_tcp_excursion_mm: largest(|x| x.true_tcp_excursion_mm),
        max_bound95_mm: largest(|x| x.bound95_mm),
        silently_wrong,
        mean_along_axis_mm: mean_along,
        mean_moves: r.moves_mean,
        median_moves: median(&run_moves),
        max_moves: run_moves.iter().copied().max().unwrap_or(0),
        run_moves,
        mean_images: r.images_mean,
        mean_robot_time_s: r.robot_time_mean_s,
        covered,
        first_failure,
        arm_limited: limited,
        pass,
    }
}

/// Whether a successful run's 95 % bound covers its true TCP error (`None`: failed run).
pub fn covers(run: &tcpcal_sim::study::StudyRun) -> Option<bool> {
    match (run.error_mm, run.bound95_mm) {
        (Some(e), Some(b)) => Some((e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt() <= b),
        _ => None,
    }
}

/// The median of counts (0 for none).
pub fn median(values: &[usize]) -> f64 {
    let mut v = values.to_vec();
    v.sort_unstable();
    match v.len() {
        0 => 0.0,
        n if n % 2 == 1 => v[n / 2] as f64,
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]) as f64,
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |x| format!("{x:.digits$}"))
}

const HEADER: &str = "cell                                      ok     max mm   rms mm  along mm   b95 mm err>b95  axis deg  turn mm ours/true  moves med/max  images  robot s  bar   first failure\n";

/// One line of the table.
fn line(r: &Row) -> String {
    let bar = match (&r.impossible_by_design, r.pass, r.arm_limited) {
        (Some(_), true, _) => "fails as designed",
        (None, true, false) => "pass",
        (None, true, true) => "pass (arm-limited: tip stiller than with the true TCP)",
        (_, false, _) => "MISS",
    };
    let mut failure = r.first_failure.clone().unwrap_or_default();
    if failure.len() > 160 {
        let cut = (0..=160)
            .rev()
            .find(|i| failure.is_char_boundary(*i))
            .unwrap_or(0);
        failure.truncate(cut);
        failure.push_str("...");
    }
    format!(
        "{:<40} {:>2}/{:<2} {:>8} {:>8} {:>9} {:>8} {:>7} {:>9} {:>18} {:>6.1} {:>4.0}/{:<3} {:>7.1} {:>8.1}  {:<5} {}\n",
        r.name,
        r.successes,
        r.runs,
        opt(r.max_tcp_error_mm, 4),
        opt(r.rms_tcp_error_mm, 4),
        opt(r.mean_along_axis_mm, 4),
        opt(r.max_bound95_mm, 4),
        r.silently_wrong,
        opt(r.max_axis_error_deg, 3),
        format!(
            "{}/{}",
            opt(r.max_tip_excursion_mm, 4),
            opt(r.max_true_tcp_excursion_mm, 4)
        ),
        r.mean_moves,
        r.median_moves,
        r.max_moves,
        r.mean_images,
        r.mean_robot_time_s,
        bar,
        failure
    )
}

/// The table of rows.
pub fn table(rows: &[Row]) -> String {
    let mut out = String::from(HEADER);
    for r in rows {
        out += &line(r);
    }
    out
}

/// Every `.json` file under `dir`, sorted.
fn cell_files(dir: &Path) -> Result<Vec<PathBuf>, String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let entries =
            std::fs::read_dir(&d).map_err(|e| format!("cannot read {}: {e}", d.display()))?;
        for entry in entries {
            let path = entry
                .map_err(|e| format!("cannot read {}: {e}", d.display()))?
                .path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|x| x == "json") {
                out.push(path);
            }
        }
    }
    out.sort();
    if out.is_empty() {
        return Err(format!("no cell files (*.json) in {}", dir.display()));
    }
    Ok(out)
}

/// Runs the matrix: the study on every cell of `dir`, a row each, printed as it finishes
/// (or one JSON array at the end); `Err` when any cell misses its bar.
pub fn run(
    dir: &Path,
    cfg: &StudyConfig,
    response: crate::response_mode::ResponseMode,
    json: bool,
) -> Result<(), String> {
    let files = cell_files(dir)?;
    let mut rows = Vec::new();
    if !json {
        print!("{HEADER}");
    }
    for path in &files {
        let name = path.strip_prefix(dir).unwrap_or(path).display().to_string();
        let row = match load(path) {
            Err(e) => Row {
                name: name.clone(),
                description: String::new(),
                impossible_by_design: None,
                runs: 0,
                successes: 0,
                max_tcp_error_mm: None,
                rms_tcp_error_mm: None,
                max_axis_error_deg: None,
                max_tip_excursion_mm: None,
                max_true_tcp_excursion_mm: None,
                max_bound95_mm: None,
                silently_wrong: 0,
                mean_along_axis_mm: None,
                mean_moves: 0.0,
                median_moves: 0.0,
                max_moves: 0,
                run_moves: Vec::new(),
                mean_images: 0.0,
                mean_robot_time_s: 0.0,
                covered: 0,
                first_failure: Some(e),
                arm_limited: false,
                pass: false,
            },
            Ok((desc, base)) => {
                let mut study = StudyConfig {
                    seed: base.seed,
                    ..cfg.clone()
                };
                response.apply(&mut study.procedure, &base);
                let report = run_study_with(&study, |seed| cell_config_on(&base, study.kind, seed));
                row(&name, &desc, &report)
            }
        };
        if !json {
            print!("{}", line(&row));
            let _ = std::io::stdout().flush();
        }
        rows.push(row);
    }
    if json {
        println!(
            "{}",
            serde_json::to_string(&rows).map_err(|e| e.to_string())?
        );
    } else {
        print!("{}", summary(&rows));
    }
    let missed: Vec<&str> = rows
        .iter()
        .filter(|r| !r.pass)
        .map(|r| r.name.as_str())
        .collect();
    if missed.is_empty() {
        Ok(())
    } else {
        let mut msg = String::new();
        let _ = write!(
            msg,
            "{} of {} cells missed the bar (success {n}/{n}, TCP <= {MAX_TCP_ERROR_MM} mm, axis <= {MAX_AXIS_ERROR_DEG} deg; on an arm whose errors move the tip more than {MAX_TCP_ERROR_MM} mm even with the true TCP, the tip as still as with the true TCP in every run; impossible cells must fail with a reason): {}",
            missed.len(),
            rows.len(),
            missed.join(", "),
            n = cfg.runs
        );
        Err(msg)
    }
}

/// The matrix's last lines: moves per calibration over every run of the cells that must
/// calibrate (median, largest), and the share of successful runs whose 95 % bound covers
/// their true TCP error.
pub fn summary(rows: &[Row]) -> String {
    let shipped: Vec<&Row> = rows
        .iter()
        .filter(|r| r.impossible_by_design.is_none())
        .collect();
    let moves: Vec<usize> = shipped.iter().flat_map(|r| r.run_moves.clone()).collect();
    let share = |rows: &[&Row]| {
        let successes: usize = rows.iter().map(|r| r.successes).sum();
        let covered: usize = rows.iter().map(|r| r.covered).sum();
        let pct = if successes > 0 {
            100.0 * covered as f64 / successes as f64
        } else {
            0.0
        };
        format!("{covered} of {successes} successful runs ({pct:.1} %)")
    };
    // On an arm-limited cell the geometric TCP is not what any tip measurement finds (its
    // arm's errors are a longer or shorter tool): its runs are counted apart.
    let measurable: Vec<&Row> = shipped.iter().copied().filter(|r| !r.arm_limited).collect();
    format!(
        "moves per calibration over {} runs of {} cells: median {:.1}, max {}\n\
         95 % bound covers the true TCP error in {}; without the arm-limited cells in {}\n",
        moves.len(),
        shipped.len(),
        median(&moves),
        moves.iter().copied().max().unwrap_or(0),
        share(&shipped),
        share(&measurable),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use tcpcal_sim::StudyKind;
    use tcpcal_sim::study::StudyRun;

    /// A report of runs each with a TCP error, our tip excursion and the true TCP's, mm.
    fn report(runs: &[(f64, f64, f64)]) -> StudyReport {
        let runs = runs
            .iter()
            .enumerate()
            .map(|(k, &(error, ours, truth))| StudyRun {
                seed: k as u64,
                tcp_mm: Some([0.0, 0.0, error]),
                error_mm: Some([0.0, 0.0, error]),
                failure: None,
                moves: 50,
                images: 50,
                robot_time_s: 10.0,
                unchecked_moves: 0,
                sphere_tcp_mm: None,
                axis_error_deg: Some(0.01),
                tip_excursion_mm: Some(ours),
                true_tcp_excursion_mm: Some(truth),
                bound95_mm: Some(0.05),
                error_along_axis_mm: Some(-error),
            })
            .collect();
        StudyReport {
            kind: StudyKind::Accuracy,
            runs,
            true_tcp_mm: [0.0; 3],
            procedure: None,
            sphere: None,
            moves_mean: 50.0,
            images_mean: 50.0,
            robot_time_mean_s: 10.0,
            failures: 0,
            unchecked_moves: 0,
        }
    }

    fn desc() -> CellDesc {
        let mut d: CellDesc = serde_json::from_value(serde_json::json!({
            "description": "test",
            "seed": 1,
            "camera": {"width_px": 640, "height_px": 480, "focal_px": 10000.0,
                "aim": {"target_mm": [650, 0, 450], "direction": [0, 1, 0], "distance_mm": 240}},
            "tool": {"family": "cone", "tcp_mm": [0, 0, 180], "rod_diameter_mm": 8, "half_angle_deg": 30},
            "start": {"tcp": {"x": 650, "y": 0, "z": 450, "a": 0, "b": 180, "c": 0}}
        }))
        .expect("a valid cell");
        d.impossible_by_design = None;
        d
    }

    #[test]
    fn a_well_mastered_arm_is_held_to_the_tcp_error() {
        let ok = row(
            "a",
            &desc(),
            &report(&[(0.03, 0.03, 0.02), (0.04, 0.03, 0.04)]),
        );
        assert!(!ok.arm_limited && ok.pass);
        // Stiller than the truth does not excuse a TCP error above the bar where the true
        // TCP itself keeps the tip within it.
        let miss = row(
            "a",
            &desc(),
            &report(&[(0.03, 0.03, 0.04), (0.06, 0.03, 0.04)]),
        );
        assert!(!miss.arm_limited && !miss.pass);
    }

    #[test]
    fn a_tcp_beyond_its_own_95_bound_counts_as_silently_wrong() {
        let mut r = report(&[(0.03, 0.03, 0.0), (0.04, 0.03, 0.0), (0.01, 0.01, 0.0)]);
        r.runs[0].bound95_mm = Some(0.02);
        r.runs[2].bound95_mm = Some(0.0099);
        let row = row("a", &desc(), &r);
        assert_eq!(row.silently_wrong, 2);
        assert_eq!(row.max_bound95_mm, Some(0.05));
        assert!((row.mean_along_axis_mm.unwrap() + 0.08 / 3.0).abs() < 1e-12);
        assert!(line(&row).contains(" 2 "), "{}", line(&row));
    }

    #[test]
    fn the_summary_gives_the_median_moves_and_the_bound_coverage() {
        let mut r = report(&[(0.03, 0.03, 0.0), (0.04, 0.03, 0.0), (0.06, 0.03, 0.0)]);
        for (k, m) in [20, 24, 31].into_iter().enumerate() {
            r.runs[k].moves = m;
        }
        let a = row("a", &desc(), &r);
        assert_eq!((a.median_moves, a.max_moves, a.covered), (24.0, 31, 2));
        let limited = Row {
            arm_limited: true,
            covered: 0,
            run_moves: vec![40],
            ..a.clone()
        };
        let text = summary(&[a, limited]);
        assert!(
            text.contains("over 4 runs of 2 cells: median 27.5, max 40"),
            "{text}"
        );
        assert!(
            text.contains("in 2 of 6 successful runs (33.3 %)"),
            "{text}"
        );
        assert!(
            text.contains("without the arm-limited cells in 2 of 3"),
            "{text}"
        );
    }

    #[test]
    fn an_arm_limited_cell_is_judged_by_tip_stillness_in_every_run() {
        let still = row(
            "a",
            &desc(),
            &report(&[(0.08, 0.07, 0.11), (0.06, 0.08, 0.12)]),
        );
        assert!(still.arm_limited && still.pass);
        assert!(line(&still).contains("arm-limited"));
        let worse = row(
            "a",
            &desc(),
            &report(&[(0.03, 0.07, 0.11), (0.04, 0.13, 0.12)]),
        );
        assert!(worse.arm_limited && !worse.pass);
        assert!(line(&worse).contains("MISS"));
    }
}
