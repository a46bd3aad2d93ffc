//! `tcpcal simulate`: the whole procedure against the digital twin, repeated, with the
//! chapter-5 table (thesis 5.2 accuracy, 5.3 precision) and the 4-point sphere baseline.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use tcpcal_procedure::ProcedureConfig;
use tcpcal_sim::study::{MethodStats, cell_config_on};
use tcpcal_sim::{StudyConfig, StudyKind, StudyReport, run_study, run_study_with};

use crate::matrix;
use crate::response_mode::ResponseMode;

/// Which study to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Study {
    /// Random initial positions (thesis 5.2).
    Accuracy,
    /// One initial position (thesis 5.3).
    Precision,
    /// The TCP check (issue 15): calibrate, then check the tool unchanged and with its TCP
    /// shifted by --shift-mm in a random direction; one JSON line per check.
    Check,
}

/// Arguments of `tcpcal simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Number of calibrations.
    #[arg(long, default_value_t = 20)]
    runs: usize,
    /// Seed of the first run (run k uses seed + k).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Accuracy (random initial positions) or precision (one initial position).
    #[arg(long, value_enum, default_value_t = Study::Accuracy)]
    study: Study,
    /// Second-stage rotation angle in degrees (default pi/8 = 22.5).
    #[arg(long)]
    angle: Option<f64>,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// With --study check: check as for a TCP read from `$TOOL_DATA` only, without the
    /// calibration's reference pose (the check centres the tip first).
    #[arg(long)]
    without_reference: bool,
    /// With --study check: how far the bent tool's TCP is shifted, mm.
    #[arg(long, default_value_t = 0.3)]
    shift_mm: f64,
    /// Run the study on the cell described in this JSON file (see `cells/`).
    #[arg(long, value_name = "FILE", conflicts_with = "matrix")]
    cell: Option<PathBuf>,
    /// Run every cell of this folder (and its subfolders) and print one row per cell; exits
    /// non-zero when a cell misses the bar.
    #[arg(long, value_name = "DIR")]
    matrix: Option<PathBuf>,
    /// Write the first frame of the cell (at its start pose) to this PNG and stop.
    #[arg(long, value_name = "PNG", requires = "cell")]
    snapshot: Option<PathBuf>,
    /// What the detector is told of each cell's camera response: `reported` (the twin's
    /// camera reports its gamma as a GigE camera does, the gain is left to the images),
    /// `told` (the whole response, as an integrator who knows the camera would say it with
    /// `--camera-response`) or `estimated` (nothing: the images alone).
    #[arg(long, value_enum, default_value_t = ResponseMode::Reported)]
    response: ResponseMode,
    /// The same as `--response told`.
    #[arg(long, conflicts_with = "response")]
    tell_response: bool,
    /// The arm of the default cell (its tip point and camera follow the arm's reach).
    #[command(flatten)]
    model: crate::kinematics::RobotModelArg,
}

impl SimulateArgs {
    fn response_mode(&self) -> ResponseMode {
        if self.tell_response {
            ResponseMode::Told
        } else {
            self.response
        }
    }
}

/// Runs the study and prints the table or the JSON.
pub fn run(args: &SimulateArgs) -> Result<(), String> {
    if args.runs < 2 {
        return Err("--runs must be at least 2 for statistics".into());
    }
    let mut procedure = ProcedureConfig::default();
    if let Some(a) = args.angle {
        if !(a.is_finite() && a > 0.0 && a < 180.0) {
            return Err(format!("--angle {a} must be between 0 and 180 degrees"));
        }
        procedure.second_stage_angle_deg = a;
    }
    let custom_arm = args.model.robot_model != tcpcal_robot::DEFAULT_MODEL;
    if custom_arm && (args.cell.is_some() || args.matrix.is_some() || args.study == Study::Check) {
        return Err(
            "--robot-model applies to the default cell of the accuracy and precision studies; \
             cell descriptions and --study check run on the KR 10 R1100 sixx"
                .into(),
        );
    }
    if args.study == Study::Check {
        return check_study(args);
    }
    let mut cfg = StudyConfig {
        runs: args.runs,
        seed: args.seed,
        kind: match args.study {
            Study::Accuracy | Study::Check => StudyKind::Accuracy,
            Study::Precision => StudyKind::Precision,
        },
        procedure,
        robot: args.model.load()?,
        ..StudyConfig::default()
    };
    if let Some(dir) = &args.matrix {
        return matrix::run(dir, &cfg, args.response_mode(), args.json);
    }
    let report = match &args.cell {
        None => run_study(&cfg),
        Some(path) => {
            let (desc, base) = matrix::load(path)?;
            if let Some(png) = &args.snapshot {
                return matrix::snapshot(&base, png);
            }
            cfg.seed = base.seed;
            args.response_mode().apply(&mut cfg.procedure, &base);
            let report = run_study_with(&cfg, |seed| cell_config_on(&base, cfg.kind, seed));
            if !args.json {
                println!("cell {}: {}", path.display(), desc.description);
                print!(
                    "{}",
                    matrix::table(&[matrix::row(&path.display().to_string(), &desc, &report)])
                );
            }
            report
        }
    };
    if args.json {
        println!("{}", json(&report)?);
    } else {
        print!("{}", table(&report));
    }
    if report.procedure.is_none() {
        return Err(format!(
            "fewer than two calibrations succeeded ({} of {} failed): {}",
            report.failures,
            report.runs.len(),
            report
                .runs
                .iter()
                .find_map(|r| r.failure.clone())
                .unwrap_or_default()
        ));
    }
    Ok(())
}

/// `--study check`: per seed, a calibration, then a check of the unchanged tool and one of
/// the tool with its TCP shifted; one JSON line per check, a summary on stderr.
fn check_study(args: &SimulateArgs) -> Result<(), String> {
    if !(args.shift_mm.is_finite() && args.shift_mm > 0.0) {
        return Err(format!(
            "--shift-mm {} must be a positive number of mm",
            args.shift_mm
        ));
    }
    let sensor = match &args.cell {
        Some(_) => None,
        None => Some(StudyConfig::default().sensor_px),
    };
    let base = match &args.cell {
        Some(path) => Some(matrix::load(path)?.1),
        None => None,
    };
    let (mut unchanged_passed, mut bent_failed, mut worst_truth, mut worst_shift) =
        (0usize, 0usize, 0.0f64, 0.0f64);
    for k in 0..args.runs as u64 {
        let seed = args.seed + k;
        for shift in [0.0, args.shift_mm] {
            let run = match (&base, sensor) {
                (Some(cfg), _) => {
                    let mut cfg = cfg.clone();
                    cfg.seed = seed;
                    tcpcal_sim::check::check_run_on(&cfg, seed, shift, !args.without_reference)
                }
                (None, Some(px)) => {
                    tcpcal_sim::check::check_run(seed, px, shift, !args.without_reference)
                }
                (None, None) => unreachable!("a sensor size or a cell"),
            };
            match run {
                Ok(r) => {
                    println!("{}", serde_json::to_string(&r).map_err(|e| e.to_string())?);
                    if shift == 0.0 {
                        unchanged_passed += usize::from(r.passed);
                    } else {
                        bent_failed += usize::from(!r.passed);
                        worst_truth = worst_truth.max(r.error_vs_truth_mm);
                        worst_shift = worst_shift.max(r.error_vs_shift_mm);
                    }
                }
                Err(e) => println!(
                    "{}",
                    serde_json::json!({"seed": seed, "shift_norm_mm": shift, "error": e})
                ),
            }
        }
    }
    eprintln!(
        "check study: unchanged tool passed {unchanged_passed}/{n}, tool shifted {s} mm failed {bent_failed}/{n}; reported deviation off the real one by at most {worst_truth:.4} mm, off the shift by at most {worst_shift:.4} mm (the shift plus the calibration's own error)",
        n = args.runs,
        s = args.shift_mm
    );
    Ok(())
}

fn json(r: &StudyReport) -> Result<String, String> {
    let p = r.procedure.as_ref();
    // Each run with its true error's length beside the bound it claimed, so coverage can be
    // counted from the JSON alone.
    let results = r
        .runs
        .iter()
        .map(|run| {
            let mut v = serde_json::to_value(run).map_err(|e| e.to_string())?;
            if let Some(o) = v.as_object_mut() {
                let norm = run
                    .error_mm
                    .map(|e| (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt());
                o.insert("error_norm_mm".into(), serde_json::json!(norm));
                o.insert(
                    "bound95_covers_error".into(),
                    serde_json::json!(matrix::covers(run)),
                );
            }
            Ok(v)
        })
        .collect::<Result<Vec<_>, String>>()?;
    let moves: Vec<usize> = r.runs.iter().map(|x| x.moves).collect();
    let value = serde_json::json!({
        "study": match r.kind { StudyKind::Accuracy => "accuracy", StudyKind::Precision => "precision" },
        "runs": r.runs.len(),
        "failures": r.failures,
        "true_tcp_mm": r.true_tcp_mm,
        "max_distance_mm": p.map(|s| s.max_distance_mm),
        "max_distance_from_mean_mm": p.map(|s| s.max_distance_from_mean_mm),
        "sigma_mm": p.map(|s| s.sigma_mm),
        "mean_error_mm": p.map(|s| s.mean_error_mm),
        "max_abs_deviation_mm": p.map(|s| s.max_abs_deviation_mm),
        "correlation_xy_zy_xz": p.map(|s| s.correlation),
        "nakagami_m_omega_mean_sd": p.map(|s| s.nakagami),
        "moves_mean": r.moves_mean,
        "moves_median": matrix::median(&moves),
        "moves_max": moves.iter().copied().max(),
        "images_mean": r.images_mean,
        "robot_time_mean_s": r.robot_time_mean_s,
        "unchecked_moves": r.unchecked_moves,
        "sphere": r.sphere,
        "results": results,
    });
    serde_json::to_string(&value).map_err(|e| e.to_string())
}

fn row(name: &str, s: &MethodStats) -> String {
    let mut out = String::new();
    out += &format!("{name}\n");
    out += "  axis   mean error [mm]   sigma [mm]   max |dev| from mean [mm]\n";
    for (k, axis) in ["X", "Y", "Z"].iter().enumerate() {
        out += &format!(
            "  {axis}      {:>+10.4}      {:>9.4}      {:>9.4}\n",
            s.mean_error_mm[k], s.sigma_mm[k], s.max_abs_deviation_mm[k]
        );
    }
    out += &format!(
        "  max distance from ground truth {:.4} mm, from the mean {:.4} mm\n",
        s.max_distance_mm, s.max_distance_from_mean_mm
    );
    out += &format!(
        "  correlation rho_xy {:+.3}  rho_zy {:+.3}  rho_xz {:+.3}\n",
        s.correlation[0], s.correlation[1], s.correlation[2]
    );
    out += &format!(
        "  Nakagami(m {:.2}, Omega {:.6}): mean {:.4} mm, sd {:.4} mm\n",
        s.nakagami[0], s.nakagami[1], s.nakagami[2], s.nakagami[3]
    );
    out
}

fn table(r: &StudyReport) -> String {
    let mut out = String::new();
    let kind = match r.kind {
        StudyKind::Accuracy => "accuracy (random initial positions, thesis 5.2)",
        StudyKind::Precision => "precision (one initial position, thesis 5.3)",
    };
    out += &format!(
        "tcpcal simulate: {kind}, {} runs, {} failed\n",
        r.runs.len(),
        r.failures
    );
    out += &format!(
        "true TCP {:.3}, {:.3}, {:.3} mm\n\n",
        r.true_tcp_mm[0], r.true_tcp_mm[1], r.true_tcp_mm[2]
    );
    match &r.procedure {
        Some(s) => out += &row("camera procedure", s),
        None => out += "camera procedure: fewer than two successful runs\n",
    }
    out += "\n";
    match &r.sphere {
        Some(s) => out += &row("4-point sphere baseline (same robot noise)", s),
        None => out += "4-point sphere baseline: not available\n",
    }
    let moves: Vec<usize> = r.runs.iter().map(|x| x.moves).collect();
    out += &format!(
        "\nper calibration: {:.1} robot moves (median {:.1}, max {}), {:.1} images, {:.1} s simulated robot time; {} moves failed the re-check\n",
        r.moves_mean,
        matrix::median(&moves),
        moves.iter().copied().max().unwrap_or(0),
        r.images_mean,
        r.robot_time_mean_s,
        r.unchecked_moves
    );
    let covered = r
        .runs
        .iter()
        .filter(|x| matrix::covers(x) == Some(true))
        .count();
    let successes = r
        .runs
        .iter()
        .filter(|x| matrix::covers(x).is_some())
        .count();
    out += &format!(
        "95 % bound covers the true TCP error in {covered} of {successes} successful runs\n"
    );
    for run in r.runs.iter().filter(|x| x.failure.is_some()) {
        out += &format!(
            "  run seed {} failed: {}\n",
            run.seed,
            run.failure.as_deref().unwrap_or("")
        );
    }
    out
}
