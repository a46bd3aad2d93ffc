//! The digital twin in-process: `tcpcal-sim`'s [`Cell`] (the simulated KR C4 on the
//! KR 10 R1100 sixx model, the reference tool mounted, the default cell camera) behind a
//! mutex, advanced by the wall clock. Ground truth stays in the cell; only the test hooks
//! expose it.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use serde_json::json;
use tcpcal_geometry::KukaFrame;
use tcpcal_kuka::kvp::{Reply, Request};
use tcpcal_sim::{Cell, CellConfig};

/// How often the twin's clock advances the controller.
const TICK: Duration = Duration::from_millis(5);

/// The twin cell, shared by the robot link, the camera and the test endpoints.
pub struct Twin {
    cell: Mutex<Cell>,
    /// Bumped by every change of what the camera sees other than the robot's pose (a
    /// tool bent through the test hook): a frame rendered before shows the old scene.
    scene: std::sync::atomic::AtomicU64,
    /// How many seconds of twin time pass per second of wall time (`--twin-speed`), as f64
    /// bits: tests that only wait for the robot run it faster than real time.
    speed_bits: std::sync::atomic::AtomicU64,
}

impl std::fmt::Debug for Twin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Twin").finish_non_exhaustive()
    }
}

impl Twin {
    /// A twin whose robot starts with the tool tip in the camera's view (as after the
    /// operator's jog), seeded for reproducible noise.
    pub fn new(seed: u64) -> Arc<Self> {
        Self::with_controller_tool(seed, KukaFrame::identity())
    }

    /// Like [`Twin::new`], with `TCPCAL_TOOL` and `$TOOL` holding `controller_tool`, as a
    /// controller does that an earlier session (or the pendant) left a tool on.
    pub fn with_controller_tool(seed: u64, controller_tool: KukaFrame) -> Arc<Self> {
        Self::for_model(tcpcal_robot::RobotModel::default(), seed, controller_tool)
    }

    /// The default cell of another arm (`--robot-model`): its kinematics, limits and
    /// controller names, the tip and camera where that arm reaches them well.
    pub fn for_model(
        model: tcpcal_robot::RobotModel,
        seed: u64,
        controller_tool: KukaFrame,
    ) -> Arc<Self> {
        let config =
            CellConfig::default_cell_for(model, seed).with_controller_tool(controller_tool);
        Arc::new(Self {
            cell: Mutex::new(Cell::new_or_home(config)),
            scene: std::sync::atomic::AtomicU64::new(0),
            speed_bits: std::sync::atomic::AtomicU64::new(1.0f64.to_bits()),
        })
    }

    /// A twin of the cell `config` (e.g. from a `cells/*.json` description); a start pose
    /// the robot cannot reach is an error here, so a bad cell file stops the bridge at start.
    pub fn from_cell(config: CellConfig) -> Result<Arc<Self>, String> {
        let cell = Cell::new(config).map_err(|e| format!("the cell cannot be set up: {e}"))?;
        Ok(Arc::new(Self {
            cell: Mutex::new(cell),
            scene: std::sync::atomic::AtomicU64::new(0),
            speed_bits: std::sync::atomic::AtomicU64::new(1.0f64.to_bits()),
        }))
    }

    /// The cell, locked. Keep the guard short: the clock and the link wait on it.
    pub fn lock(&self) -> MutexGuard<'_, Cell> {
        // A panic while holding the lock cannot leave the cell half-updated in a way that
        // matters more than stopping the twin would; keep serving.
        self.cell
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Runs the twin's clock `speed` times as fast as the wall clock (1 is real time).
    pub fn set_speed(&self, speed: f64) {
        self.speed_bits
            .store(speed.to_bits(), std::sync::atomic::Ordering::SeqCst);
    }

    fn speed(&self) -> f64 {
        f64::from_bits(self.speed_bits.load(std::sync::atomic::Ordering::SeqCst))
    }

    /// Advances the cell with the wall clock (times its speed) until the twin is dropped.
    pub fn spawn_clock(self: &Arc<Self>) {
        let weak = Arc::downgrade(self);
        tokio::spawn(async move {
            let mut last = Instant::now();
            let mut tick = tokio::time::interval(TICK);
            loop {
                tick.tick().await;
                let Some(twin) = weak.upgrade() else { break };
                let now = Instant::now();
                let dt = (now - last).as_secs_f64() * twin.speed();
                twin.lock().advance(dt);
                last = now;
            }
        });
    }

    /// Answers one KUKAVARPROXY request, as the controller's KUKAVARPROXY would.
    pub fn handle(&self, request: &Request) -> Reply {
        self.lock().handle(request)
    }

    /// Fault injection for tests: the bridge's link to the twin fails right after its next
    /// `TCPCAL_GO` write reached the controller, as a KUKAVARPROXY connection that drops.
    pub fn drop_link_after_next_go(&self) {
        self.lock().faults_mut().drop_link_after_go = true;
    }

    /// Fault injection for tests: the bridge's link to the twin fails right after its next
    /// write of `name` reached the controller (the write took effect, its reply is lost).
    pub fn drop_link_after_next_write_of(&self, name: &str) {
        self.lock().faults_mut().drop_link_after_write = Some(name.to_string());
    }

    /// Fault injection for tests: the controller runs an older `tcpcal.src` without
    /// `TCPCAL_ABORT` (reads and writes of it fail, as KUKAVARPROXY answers unknown names).
    pub fn emulate_controller_without_abort(&self) {
        self.lock().faults_mut().without_abort = true;
    }

    /// Fault injection for tests: the operator restarts `tcpcal.src` on the pendant (a
    /// move in flight stops where it is and is dropped; status READY).
    pub fn restart_program(&self) {
        self.lock().restart_program();
    }

    /// The flange pose the robot really has (with repeatability noise), base frame.
    pub fn true_flange(&self) -> KukaFrame {
        self.lock().true_flange()
    }

    /// Ground truth for tests: the tool's TCP in the flange frame and where it really is.
    pub fn ground_truth(&self) -> serde_json::Value {
        let cell = self.lock();
        let tcp_flange = cell.true_tcp_mm();
        let tcp = cell.true_tcp_base_mm();
        json!({
            "tcp_flange_mm": [tcp_flange.x, tcp_flange.y, tcp_flange.z],
            "true_flange": cell.true_flange(),
            "tcp_base_mm": [tcp.x, tcp.y, tcp.z],
            "camera_pose": cell.camera().pose,
        })
    }

    /// Test hook: bends the mounted tool by `shift_mm` (flange frame); the new truth.
    pub fn bend_tool(&self, shift_mm: [f64; 3]) -> Result<serde_json::Value, String> {
        self.lock().bend_tool(shift_mm)?;
        self.scene.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        Ok(self.ground_truth())
    }

    /// The version of what the camera sees besides the robot's pose: a render of an older
    /// version is stale even at the same pose.
    pub fn scene_version(&self) -> u64 {
        self.scene.load(std::sync::atomic::Ordering::SeqCst)
    }

    /// The controller's own log of executed moves.
    pub fn move_log(&self) -> serde_json::Value {
        let cell = self.lock();
        let moves: Vec<_> = cell
            .move_log()
            .iter()
            .map(|m| {
                json!({
                    "seq": m.seq, "move_type": m.move_type.code(), "from_deg": m.from_deg,
                    "to_deg": m.to_deg, "start_s": m.start_s, "end_s": m.end_s,
                    "true_flange": m.true_flange,
                })
            })
            .collect();
        json!({ "moves": moves })
    }
}
