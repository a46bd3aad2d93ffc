//! `tcpcal fk` and `tcpcal ik`: the kinematics of a robot model (`--robot-model`, default
//! the KR 10 R1100 sixx) from the command line.
//!
//! `fk` prints the flange pose (KUKA FLANGE frame, mm and degrees, R = Rz(a) Ry(b) Rx(c))
//! as one JSON object; `ik` prints every solution within the software limits, nearest to
//! `--near` (default HOME) first.

use clap::Args;
use serde::Serialize;
use tcpcal_robot::{Axes, DEFAULT_MODEL, IkSolution, KukaFrame, RobotModel};

/// `--robot-model NAME|FILE`: a shipped model, or `NAME.opw.json` with `NAME.urdf` next to it.
#[derive(Args, Debug, Clone)]
pub struct RobotModelArg {
    /// Robot model: a shipped name (kr6_r700_sixx, kr6_r900_sixx, kr10_r1100_sixx, kr16_2,
    /// kr210_r2700_extra) or the path of a NAME.opw.json with NAME.urdf next to it.
    #[arg(long = "robot-model", value_name = "NAME|FILE", default_value = DEFAULT_MODEL)]
    pub robot_model: String,
}

impl RobotModelArg {
    /// Loads the model (files are read here, in the shell).
    pub fn load(&self) -> Result<RobotModel, String> {
        load_robot_model(&self.robot_model)
    }
}

/// Loads `--robot-model NAME|FILE`; the error lists the shipped names.
pub fn load_robot_model(arg: &str) -> Result<RobotModel, String> {
    RobotModel::resolve(arg, |path| {
        std::fs::read_to_string(path).map_err(|e| e.to_string())
    })
    .map_err(|e| e.to_string())
}

/// Arguments of `tcpcal fk`.
#[derive(Args, Debug)]
#[command(allow_negative_numbers = true)]
pub struct FkArgs {
    /// Axis values A1 A2 A3 A4 A5 A6 in degrees (controller axis values).
    #[arg(num_args = 6, value_names = ["A1", "A2", "A3", "A4", "A5", "A6"], value_parser = finite_number, required = true)]
    pub axes: Vec<f64>,
    #[command(flatten)]
    pub model: RobotModelArg,
}

/// Arguments of `tcpcal ik`.
#[derive(Args, Debug)]
#[command(allow_negative_numbers = true)]
pub struct IkArgs {
    /// Flange pose X Y Z (mm) A B C (deg) in the base frame.
    #[arg(num_args = 6, value_names = ["X", "Y", "Z", "A", "B", "C"], value_parser = finite_number, required = true)]
    pub pose: Vec<f64>,
    /// Current axes "A1,A2,A3,A4,A5,A6" in degrees: solutions are sorted by distance to
    /// them, and they decide A4 at a wrist singularity. Default HOME (0,-90,90,0,0,0).
    #[arg(long, allow_hyphen_values = true, value_name = "A1,..,A6")]
    pub near: Option<String>,
    #[command(flatten)]
    pub model: RobotModelArg,
}

/// A finite number (NaN and infinity are refused with a clear message).
fn finite_number(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("`{s}` is not a finite number")),
        Err(_) => Err(format!("`{s}` is not a number")),
    }
}

fn six(values: &[f64], what: &str) -> Result<[f64; 6], String> {
    <[f64; 6]>::try_from(values).map_err(|_| format!("{what}: give exactly 6 numbers"))
}

/// `tcpcal fk`: prints `{"x","y","z","a","b","c"}` of the flange pose.
pub fn run_fk(args: &FkArgs) -> Result<(), String> {
    let axes = Axes(six(&args.axes, "axes")?);
    let model = args.model.load()?;
    let limits = model.limits;
    if let Some((i, v)) = limits.first_violation(&axes) {
        eprintln!(
            "warning: A{} = {v} deg is outside its software limits {}..{} deg",
            i + 1,
            limits.min_deg[i],
            limits.max_deg[i]
        );
    }
    let pose: KukaFrame = model.forward(&axes);
    println!(
        "{}",
        serde_json::to_string(&pose).map_err(|e| e.to_string())?
    );
    Ok(())
}

/// JSON output of `tcpcal ik`.
#[derive(Serialize)]
struct IkOutput {
    /// The requested flange pose.
    pose: KukaFrame,
    /// The axes the solutions are sorted by.
    near: [f64; 6],
    /// Index of the nearest solution (always 0: the list is sorted).
    nearest: usize,
    /// Every solution within the limits, nearest first.
    solutions: Vec<IkSolution>,
}

/// `tcpcal ik`: prints the solutions within limits as JSON.
pub fn run_ik(args: &IkArgs) -> Result<(), String> {
    let [x, y, z, a, b, c] = six(&args.pose, "pose")?;
    let pose = KukaFrame::new(x, y, z, a, b, c);
    let model = args.model.load()?;
    let near = match &args.near {
        None => model.home,
        Some(text) => {
            let values = text
                .split(',')
                .map(|v| finite_number(v).map_err(|e| format!("--near: {e}")))
                .collect::<Result<Vec<f64>, String>>()?;
            Axes(six(&values, "--near")?)
        }
    };
    let solutions = model.inverse_all(&pose, &near).map_err(|e| e.to_string())?;
    let out = IkOutput {
        pose,
        near: near.0,
        nearest: 0,
        solutions,
    };
    println!(
        "{}",
        serde_json::to_string(&out).map_err(|e| e.to_string())?
    );
    Ok(())
}
