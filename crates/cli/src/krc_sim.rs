//! `tcpcal krc-sim`: the simulated KR C4 as a KUKAVARPROXY server.
//!
//! The controller logic (variables, the `krl/tcpcal.src` loop, motion, noise) is the pure
//! `tcpcal_sim::controller`; this shell adds the sockets and the wall clock: simulated time
//! advances with real time, a thread per client, read timeouts, and an idle timeout that
//! drops silent clients as KUKAVARPROXY does (30 s). Malformed requests get a failure reply
//! with their message id when it is known; oversized or unframeable input closes the
//! connection. One log line per executed (or refused) move goes to stdout.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread;
use std::time::{Duration, Instant};

use clap::Args;
use tcpcal_geometry::KukaFrame;
use tcpcal_kuka::MoveType;
use tcpcal_kuka::kvp::{FrameBuffer, Limits, encode_reply};
use tcpcal_sim::controller::{
    Controller, ControllerConfig, ControllerEvent, DEFAULT_NOISE_SIGMA_MM,
};
use tcpcal_sim::kr10::KukaArm;

/// KUKAVARPROXY drops a client after this long without a request.
const DEFAULT_IDLE_TIMEOUT_S: f64 = 30.0;
/// Period of the background clock that lets moves finish while nobody asks.
const TICK: Duration = Duration::from_millis(5);
/// Most clients served at once (KUKAVARPROXY serves 10; the twin is more generous).
const MAX_CLIENTS: usize = 32;
/// Bytes read from a socket at a time.
const READ_CHUNK: usize = 4096;
/// A client that does not take its reply within this time is dropped.
const WRITE_TIMEOUT: Duration = Duration::from_secs(5);

/// Options of `tcpcal krc-sim`.
#[derive(Args, Debug)]
pub struct KrcSimArgs {
    /// Address to listen on (KUKAVARPROXY uses port 7000; port 0 picks a free one).
    #[arg(long, default_value = "127.0.0.1:7000")]
    listen: SocketAddr,
    /// Seed of the pose repeatability noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Pose repeatability noise, sigma per Cartesian axis in mm.
    #[arg(long = "noise-mm", default_value_t = DEFAULT_NOISE_SIGMA_MM)]
    noise_mm: f64,
    /// Initial $TOOL (and TCPCAL_TOOL) as X,Y,Z,A,B,C in mm and degrees (default: flange).
    #[arg(long, value_parser = parse_frame, allow_hyphen_values = true)]
    tool: Option<KukaFrame>,
    /// Drop a client after this many seconds without a request.
    #[arg(long = "idle-timeout-s", default_value_t = DEFAULT_IDLE_TIMEOUT_S)]
    idle_timeout_s: f64,
    /// Fault for tests: close the client's connection right after the first write of this
    /// variable took effect, without its reply (a link lost between write and read back).
    #[arg(long = "drop-link-after-write", value_name = "NAME")]
    drop_link_after_write: Option<String>,
    /// Fault for tests: close the client's connection when the first write of this
    /// variable arrives, before it takes effect (a request lost with the link).
    #[arg(long = "drop-link-before-write", value_name = "NAME")]
    drop_link_before_write: Option<String>,
    #[command(flatten)]
    model: crate::kinematics::RobotModelArg,
}

/// Parses `X,Y,Z,A,B,C`.
fn parse_frame(text: &str) -> Result<KukaFrame, String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("tool must be X,Y,Z,A,B,C in mm and degrees: {e}"))?;
    match values.as_slice() {
        &[x, y, z, a, b, c] if values.iter().all(|v| v.is_finite()) => {
            Ok(KukaFrame::new(x, y, z, a, b, c))
        }
        _ => Err(format!(
            "tool must be six finite numbers X,Y,Z,A,B,C, got {} value(s)",
            values.len()
        )),
    }
}

/// The controller with the wall-clock instant its simulated time corresponds to.
struct Twin {
    controller: Controller,
    last: Instant,
}

/// Locks the twin and brings its simulated time up to now, printing what happened.
fn sync(twin: &Mutex<Twin>) -> MutexGuard<'_, Twin> {
    // A panic while holding the lock cannot leave the controller inconsistent in a way that
    // matters more than stopping the server, so a poisoned lock is simply taken over.
    let mut guard = twin
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let now = Instant::now();
    let dt = now.duration_since(guard.last).as_secs_f64();
    guard.last = now;
    for event in guard.controller.advance(dt) {
        log_event(&event);
    }
    guard
}

fn fmt_axes(q: &[f64; 6]) -> String {
    q.iter()
        .map(|v| format!("{v:.3}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The simulator's own log: one line per move.
fn log_event(event: &ControllerEvent) {
    match event {
        ControllerEvent::Started { .. } => {}
        ControllerEvent::Moved(m) => {
            let kind = match m.move_type {
                MoveType::Ptp => "PTP",
                MoveType::Lin => "LIN",
                MoveType::PtpAxes => "PTP_AXES",
            };
            let f = &m.true_flange;
            println!(
                "move seq={} {kind} axes [{}] -> [{}] in {:.3} s; flange (true) X {:.4} Y {:.4} Z {:.4} A {:.4} B {:.4} C {:.4}",
                m.seq,
                fmt_axes(&m.from_deg),
                fmt_axes(&m.to_deg),
                m.end_s - m.start_s,
                f.x,
                f.y,
                f.z,
                f.a,
                f.b,
                f.c
            );
        }
        ControllerEvent::Aborted(m) => println!(
            "aborted seq={} axes [{}] -> braked at [{}] after {:.3} s",
            m.seq,
            fmt_axes(&m.from_deg),
            fmt_axes(&m.to_deg),
            m.end_s - m.start_s
        ),
        ControllerEvent::Refused {
            seq,
            status,
            reason,
        } => println!("refused seq={seq} status={status}: {reason}"),
        ControllerEvent::Stopped { seq, message } => {
            println!("STOP seq={seq}: {message} (restart krc-sim to acknowledge)");
        }
    }
}

/// A `--drop-link-*-write` fault: the variable, until a write of it consumed it.
type DropOnWrite = Mutex<Option<String>>;

/// The link faults of the command line, shared by the clients' threads.
struct Faults {
    before: DropOnWrite,
    after: DropOnWrite,
}

/// Logs a `--drop-link-WHEN-write` fault firing on `name`; the reason the client is closed.
fn dropped(when: &str, name: &str) -> String {
    println!("fault: link dropped {when} the write of {name}");
    flush();
    format!("closed {when} the write of {name} (--drop-link-{when}-write)")
}

/// True when `request` consumes the armed fault.
fn drops_after(request: &tcpcal_kuka::kvp::Request, armed: &DropOnWrite) -> bool {
    if !matches!(request.command, tcpcal_kuka::kvp::Command::Write(_)) {
        return false;
    }
    let mut guard = armed
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let hit = guard
        .as_deref()
        .is_some_and(|n| n.trim().eq_ignore_ascii_case(request.name.trim()));
    if hit {
        *guard = None;
    }
    hit
}

/// Serves one client until it disconnects, misbehaves beyond repair, or idles out.
fn serve(
    mut stream: TcpStream,
    twin: &Mutex<Twin>,
    idle: Duration,
    armed: &Faults,
) -> Result<(), String> {
    stream
        .set_read_timeout(Some(idle))
        .and_then(|()| stream.set_write_timeout(Some(WRITE_TIMEOUT)))
        .and_then(|()| stream.set_nodelay(true))
        .map_err(|e| format!("cannot configure the socket: {e}"))?;
    let mut frames = FrameBuffer::new(Limits::default());
    let mut chunk = [0u8; READ_CHUNK];
    loop {
        let n = match stream.read(&mut chunk) {
            Ok(0) => return Ok(()),
            Ok(n) => n,
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                return Err(format!("idle for {} s, dropped", idle.as_secs_f64()));
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(e) => return Err(format!("read failed: {e}")),
        };
        frames.push(&chunk[..n]).map_err(|e| format!("{e}"))?;
        loop {
            let reply = match frames.next_request() {
                Ok(None) => break,
                Ok(Some(request)) => {
                    if drops_after(&request, &armed.before) {
                        return Err(dropped("before", &request.name));
                    }
                    let reply = sync(twin).controller.handle(&request);
                    if drops_after(&request, &armed.after) {
                        return Err(dropped("after", &request.name));
                    }
                    reply
                }
                Err((error, reply)) => {
                    let Some(reply) = reply else {
                        return Err(format!("malformed request, closing: {error}"));
                    };
                    if !error.is_recoverable() {
                        send(&mut stream, &reply)?;
                        return Err(format!("malformed request, closing: {error}"));
                    }
                    eprintln!("krc-sim: malformed request answered with a failure reply: {error}");
                    reply
                }
            };
            send(&mut stream, &reply)?;
        }
    }
}

fn send(stream: &mut TcpStream, reply: &tcpcal_kuka::kvp::Reply) -> Result<(), String> {
    let bytes = encode_reply(reply).map_err(|e| e.to_string())?;
    // One write per reply: clients such as py-openshowvar read a reply with a single recv.
    stream
        .write_all(&bytes)
        .map_err(|e| format!("write failed: {e}"))
}

/// Runs the simulator until the process is stopped.
pub fn run(args: &KrcSimArgs) -> Result<(), String> {
    if !(args.noise_mm.is_finite() && args.noise_mm >= 0.0) {
        return Err(format!(
            "--noise-mm must be a finite number >= 0, got {}",
            args.noise_mm
        ));
    }
    if !(args.idle_timeout_s.is_finite() && args.idle_timeout_s > 0.0) {
        return Err("--idle-timeout-s must be a positive number of seconds".into());
    }
    let idle = Duration::from_secs_f64(args.idle_timeout_s);
    let model = args.model.load()?;
    let config = ControllerConfig {
        seed: args.seed,
        noise_sigma_mm: args.noise_mm,
        tool: args.tool.unwrap_or_else(KukaFrame::identity),
        ..ControllerConfig::for_model(&model)
    };
    let listener = TcpListener::bind(args.listen).map_err(|e| {
        format!(
            "cannot listen on {}: {e} (is the port in use?)",
            args.listen
        )
    })?;
    let addr = listener
        .local_addr()
        .map_err(|e| format!("cannot read the bound address: {e}"))?;
    let twin = Arc::new(Mutex::new(Twin {
        controller: Controller::new(config, Box::new(KukaArm::for_model(&model))),
        last: Instant::now(),
    }));
    println!(
        "krc-sim: KUKAVARPROXY listening on {addr} ({} at HOME, seed {}, noise {} mm)",
        model.display_name, args.seed, args.noise_mm
    );
    flush();

    let clock = Arc::clone(&twin);
    thread::spawn(move || {
        loop {
            thread::sleep(TICK);
            drop(sync(&clock));
            flush();
        }
    });

    let armed = Arc::new(Faults {
        before: Mutex::new(args.drop_link_before_write.clone()),
        after: Mutex::new(args.drop_link_after_write.clone()),
    });
    let clients = Arc::new(AtomicUsize::new(0));
    for incoming in listener.incoming() {
        let stream = match incoming {
            Ok(s) => s,
            Err(e) => {
                eprintln!("krc-sim: accept failed: {e}");
                continue;
            }
        };
        let peer = stream
            .peer_addr()
            .map_or_else(|_| "?".to_string(), |a| a.to_string());
        if clients.load(Ordering::SeqCst) >= MAX_CLIENTS {
            eprintln!("krc-sim: {peer}: refused, {MAX_CLIENTS} clients already connected");
            continue;
        }
        clients.fetch_add(1, Ordering::SeqCst);
        let twin = Arc::clone(&twin);
        let count = Arc::clone(&clients);
        let armed = Arc::clone(&armed);
        thread::spawn(move || {
            eprintln!("krc-sim: {peer}: connected");
            match serve(stream, &twin, idle, &armed) {
                Ok(()) => eprintln!("krc-sim: {peer}: disconnected"),
                Err(e) => eprintln!("krc-sim: {peer}: {e}"),
            }
            count.fetch_sub(1, Ordering::SeqCst);
        });
    }
    Ok(())
}

fn flush() {
    let _ = std::io::stdout().flush();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tool_option_parses_six_numbers() {
        let f = parse_frame("4.11,-21.95,187.58,0,0,0").unwrap();
        assert_eq!(f, KukaFrame::new(4.11, -21.95, 187.58, 0.0, 0.0, 0.0));
        assert!(parse_frame("1,2,3").is_err());
        assert!(parse_frame("1,2,3,4,5,x").is_err());
        assert!(parse_frame("1,2,3,4,5,inf").is_err());
    }
}
