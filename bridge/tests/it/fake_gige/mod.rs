//! Aravis' fake GigE Vision camera (`arv-fake-gv-camera-0.8` from Debian's aravis-tools) on
//! 127.0.0.1 for the GigE tests: started, held alone and killed, and opened once it answers.
#![allow(dead_code)]

use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

const FAKE_CAMERA: &str = "arv-fake-gv-camera-0.8";
/// Where it listens (opened by address: unicast only, no discovery broadcast).
pub const ADDRESS: &str = "127.0.0.1";

/// One fake camera at a time inside a test binary: they would share the GVCP port of
/// 127.0.0.1 (across binaries, nextest's `gige-camera` test group does the same).
static ONE_CAMERA: Mutex<()> = Mutex::new(());

/// The fake camera, killed when dropped (and the next test's turn then).
pub struct Fake {
    child: Child,
    _one: MutexGuard<'static, ()>,
}

impl Drop for Fake {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts the fake camera on loopback once no other test of this binary holds one.
pub fn fake_camera() -> Fake {
    let one = ONE_CAMERA.lock().unwrap_or_else(PoisonError::into_inner);
    let child = Command::new(FAKE_CAMERA)
        .args(["-i", ADDRESS])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("arv-fake-gv-camera-0.8 (apt install aravis-tools)");
    Fake { child, _one: one }
}

/// `open()`'s value, retried for up to 20 s while the fake camera starts up.
pub fn until_it_answers<T, E: std::fmt::Display>(mut open: impl FnMut() -> Result<T, E>) -> T {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        match open() {
            Ok(v) => return v,
            Err(e) if Instant::now() < deadline => {
                eprintln!("waiting for the fake camera: {e}");
                std::thread::sleep(Duration::from_millis(300));
            }
            Err(e) => panic!("the fake GigE camera never answered: {e}"),
        }
    }
}
