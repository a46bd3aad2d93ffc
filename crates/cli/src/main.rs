//! `tcpcal`: the command line of the TCP calibration system.
//!
//! Each subcommand lives in its own module; `main` only parses and dispatches,
//! and turns every error into words on stderr with exit code 2 (never a panic).

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod amplification;
mod detect;
mod kinematics;
mod krc_sim;
mod matrix;
mod plant;
mod plant_view;
mod response_mode;
mod simulate;
mod solve;

/// Exit code for any failure the user can act on (bad input, no detection, ...).
const EXIT_FAILURE: u8 = 2;

/// Camera-based Tool Center Point calibration for KUKA robots.
#[derive(Parser, Debug)]
#[command(name = "tcpcal", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Print the version of tcpcal and of its browser protocol.
    Version,
    /// Find the tool tip in a backlit image (PNG, TIFF, PGM; 8/16 bit): u, v px, direction, confidence.
    Detect(detect::DetectArgs),
    /// Print the error amplification matrix (thesis 4.43/4.45) as JSON.
    Amplification(amplification::AmplificationArgs),
    /// Simulated KR C4 as a KUKAVARPROXY server running the krl/tcpcal.src loop.
    KrcSim(krc_sim::KrcSimArgs),
    /// Forward kinematics: flange pose of axes A1..A6 (deg) as JSON {"x","y","z","a","b","c"}.
    Fk(kinematics::FkArgs),
    /// Run the whole calibration against the digital twin and print the chapter-5 table.
    Simulate(simulate::SimulateArgs),
    /// Inverse kinematics: all axis solutions within limits of a flange pose X Y Z A B C.
    Ik(kinematics::IkArgs),
    /// Serve the read-only plant page: every cell's tools, checks and drift from the plant database.
    Plant(plant::PlantArgs),
    /// Re-solve a session recorded by tcpcal-bridge --session-dir offline and print the TCP.
    Solve(solve::SolveArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result: Result<(), String> = match cli.command {
        Command::Amplification(args) => amplification::run(&args),
        Command::Detect(args) => detect::run(&args),
        Command::KrcSim(args) => krc_sim::run(&args),
        Command::Fk(args) => kinematics::run_fk(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Ik(args) => kinematics::run_ik(&args),
        Command::Solve(args) => solve::run(&args),
        Command::Plant(args) => plant::run(&args),
        Command::Version => {
            println!(
                "tcpcal {} (protocol {})",
                env!("CARGO_PKG_VERSION"),
                PROTOCOL_VERSION
            );
            Ok(())
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}

use tcpcal_protocol::PROTOCOL_VERSION;
