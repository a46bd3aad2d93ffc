//! `tcpcal-bridge`: serves the tcpcal browser app and its WebSocket on one port.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use clap::Parser;
use tcpcal_bridge::{Config, serve};

/// Serves the tcpcal browser app, relays robot commands and streams camera frames.
#[derive(Parser, Debug)]
#[command(name = "tcpcal-bridge", version, about)]
struct Args {
    /// Address to listen on. 127.0.0.1 keeps the bridge private to this machine;
    /// any other address requires --token.
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: SocketAddr,
    /// Directory of the browser app (index.html, pkg/).
    #[arg(long, default_value = "web")]
    web_dir: PathBuf,
    /// Operator token; a random one is made and printed when absent.
    #[arg(long)]
    token: Option<String>,
    /// Further allowed Origins for the WebSocket (e.g. http://cell-pc:8080); repeatable.
    #[arg(long = "allow-origin")]
    allow_origin: Vec<String>,
    /// Robot: `sim` (the digital twin, in-process) or `kvp://HOST:7000` (KUKAVARPROXY on a
    /// KR C4, or `tcpcal krc-sim`).
    #[arg(long, default_value = "sim")]
    robot: String,
    /// Camera: `sim` (twin camera), `pattern[:WxH]`, `folder:DIR`, `v4l:/dev/videoN`
    /// (feature v4l), `gige:ADDRESS` (feature gige), or `none`.
    #[arg(long, default_value = "sim")]
    camera: String,
    /// Frame rate of the sim, pattern and folder sources (and requested from GigE cameras).
    #[arg(long, default_value_t = tcpcal_bridge::camera::DEFAULT_FPS)]
    camera_fps: f64,
    /// Binning of the frames sent to observers (1: full resolution, 2: half size, ...).
    #[arg(long, default_value_t = tcpcal_bridge::camera::DEFAULT_OBSERVER_BINNING)]
    observer_binning: u8,
    /// Session log directory: JSON lines of every command, reply, state and result.
    #[arg(long)]
    session_dir: Option<PathBuf>,
    /// With --session-dir: also save the first frame after every completed move as PNG.
    #[arg(long)]
    log_frames: bool,
    /// JSON file with the motion check (robot crate MotionConfig: limits, max_step_mm,
    /// max_step_deg, workspace {min_mm, max_mm}, ...); defaults suit the calibration cell.
    #[arg(long)]
    motion_config: Option<PathBuf>,
    /// Seed of the twin's noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Serve GET /test/ground-truth and /test/move-log (twin only, for end-to-end tests).
    #[arg(long)]
    test_hooks: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::from(2);
        }
    };
    match runtime.block_on(run(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

async fn run(args: Args) -> Result<(), String> {
    if !args.listen.ip().is_loopback() && args.token.is_none() {
        return Err(format!(
            "listening on {} exposes the robot to the network: pass --token with a secret operator token",
            args.listen
        ));
    }
    if !args.web_dir.join("index.html").is_file() {
        return Err(format!(
            "{} has no index.html: pass --web-dir pointing at the web/ folder of tcpcal (or use `cargo xtask run`)",
            args.web_dir.display()
        ));
    }
    let token = match args.token {
        Some(t) if t.is_empty() => return Err("--token must not be empty".into()),
        Some(t) => t,
        None => tcpcal_bridge::random_token()
            .map_err(|e| format!("cannot make an operator token: {e}"))?,
    };
    let listener = tokio::net::TcpListener::bind(args.listen)
        .await
        .map_err(|e| {
            format!(
                "cannot listen on {}: {e} (is another bridge running? use --listen)",
                args.listen
            )
        })?;
    let addr = listener.local_addr().map_err(|e| e.to_string())?;
    let motion = match &args.motion_config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
            serde_json::from_str(&text)
                .map_err(|e| format!("{} is not a motion configuration: {e}", path.display()))?
        }
        None => tcpcal_bridge::MotionConfig::default(),
    };
    if args.observer_binning == 0 {
        return Err("--observer-binning must be at least 1".into());
    }
    let services = tcpcal_bridge::start_services(&tcpcal_bridge::ServiceOptions {
        robot: args.robot.clone(),
        camera: args.camera.clone(),
        fps: args.camera_fps,
        session_dir: args.session_dir.clone(),
        log_frames: args.log_frames,
        seed: args.seed,
        link: tcpcal_bridge::LinkConfig::default(),
        motion,
    })?;
    let config = Arc::new(Config {
        web_dir: args.web_dir,
        token: token.clone(),
        extra_origins: args.allow_origin,
        test_hooks: args.test_hooks,
        observer_binning: args.observer_binning,
        session: tcpcal_bridge::SessionLimits::default(),
    });
    println!(
        "tcpcal-bridge {} listening on http://{addr}/",
        env!("CARGO_PKG_VERSION")
    );
    println!("operator: http://{addr}/#token={token}");
    println!("observers (read-only): http://{addr}/");
    println!(
        "robot: {}; camera: {}",
        services.robot.description(),
        services
            .camera
            .as_ref()
            .map(|c| c.info.source.as_str())
            .unwrap_or("none")
    );
    if config.test_hooks {
        println!("test hooks on: /test/ground-truth, /test/move-log (never use in production)");
    }
    println!("press Ctrl-C to stop");
    let shutdown = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    serve(listener, config, services, shutdown).await;
    println!("tcpcal-bridge stopped");
    Ok(())
}
