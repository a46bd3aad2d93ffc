//! The digital twin in-process: the simulated KR C4 of `tcpcal_sim::controller` on the
//! KR 10 R1100 sixx model, advanced by the wall clock, with the reference tool mounted
//! and the default cell camera. Ground truth stays here; only the test hooks expose it.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use serde_json::json;
use tcpcal_geometry::KukaFrame;
use tcpcal_kuka::kvp::{self, Command};
use tcpcal_kuka::kvp::{Reply, Request};
use tcpcal_robot::{HOME, JointLimits, inverse};
use tcpcal_sim::camera::{CameraModel, ToolModel, default_flange_pose};
use tcpcal_sim::controller::names;
use tcpcal_sim::controller::{Controller, ControllerConfig};
use tcpcal_sim::kr10::Kr10Model;

/// How often the twin's clock advances the controller.
const TICK: Duration = Duration::from_millis(5);

/// The twin controller, tool and camera of the default cell.
pub struct Twin {
    controller: Mutex<Controller>,
    /// The tool really mounted (ground truth: its TCP is what calibration must find).
    pub tool: ToolModel,
    /// The camera of the cell.
    pub camera: CameraModel,
    /// Fault injection: the link fails right after the next write of `TCPCAL_GO`.
    link_drop_after_go: AtomicBool,
    /// Fault injection: `TCPCAL_ABORT` is unknown, as on a controller with an older
    /// `tcpcal.src`.
    without_abort: AtomicBool,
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
        let tool = ToolModel::default();
        let limits = JointLimits::default();
        let start = inverse(&default_flange_pose(&tool), &HOME, &limits)
            .map(|s| s.axes.0)
            .unwrap_or(HOME.0);
        let config = ControllerConfig {
            seed,
            initial_axes_deg: start,
            tool: controller_tool,
            ..ControllerConfig::default()
        };
        let controller = Controller::new(config, Box::new(Kr10Model::default()));
        Arc::new(Self {
            controller: Mutex::new(controller),
            tool,
            camera: CameraModel::default_cell(),
            link_drop_after_go: AtomicBool::new(false),
            without_abort: AtomicBool::new(false),
        })
    }

    /// Fault injection for tests: the bridge's link to the twin fails right after its next
    /// `TCPCAL_GO` write reached the controller, as a KUKAVARPROXY connection that drops.
    pub fn drop_link_after_next_go(&self) {
        self.link_drop_after_go.store(true, Ordering::SeqCst);
    }

    /// Consumes an injected link drop (see [`Twin::drop_link_after_next_go`]).
    pub fn take_link_drop_after_go(&self) -> bool {
        self.link_drop_after_go.swap(false, Ordering::SeqCst)
    }

    fn lock(&self) -> MutexGuard<'_, Controller> {
        // A panic while holding the lock cannot leave the controller half-updated in a
        // way that matters more than stopping the twin would; keep serving.
        self.controller
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Advances the controller with the wall clock until the twin is dropped.
    pub fn spawn_clock(self: &Arc<Self>) {
        let weak = Arc::downgrade(self);
        tokio::spawn(async move {
            let mut last = Instant::now();
            let mut tick = tokio::time::interval(TICK);
            loop {
                tick.tick().await;
                let Some(twin) = weak.upgrade() else { break };
                let now = Instant::now();
                twin.lock().advance((now - last).as_secs_f64());
                last = now;
            }
        });
    }

    /// Answers one KUKAVARPROXY request, as the controller's KUKAVARPROXY would.
    pub fn handle(&self, request: &Request) -> Reply {
        if self.without_abort.load(Ordering::SeqCst)
            && request.name.eq_ignore_ascii_case(names::ABORT)
        {
            let mode = match request.command {
                Command::Read => kvp::MODE_READ,
                Command::Write(_) => kvp::MODE_WRITE,
            };
            return Reply::failure(request.msg_id, mode, "");
        }
        self.lock().handle(request)
    }

    /// Fault injection for tests: the controller runs an older `tcpcal.src` without
    /// `TCPCAL_ABORT` (reads and writes of it fail, as KUKAVARPROXY answers unknown names).
    pub fn emulate_controller_without_abort(&self) {
        self.without_abort.store(true, Ordering::SeqCst);
    }

    /// Fault injection for tests: the operator restarts `tcpcal.src` on the pendant (a
    /// move in flight stops where it is and is dropped; status READY).
    pub fn restart_program(&self) {
        self.lock().restart_program();
    }

    /// The flange pose the robot really has (with repeatability noise), base frame.
    pub fn true_flange(&self) -> KukaFrame {
        self.lock().true_flange_pose()
    }

    /// Ground truth for tests: the tool's TCP in the flange frame and where it really is.
    pub fn ground_truth(&self) -> serde_json::Value {
        let flange = self.true_flange();
        let tcp = self.tool.tcp_base(&flange);
        json!({
            "tcp_flange_mm": [self.tool.tcp_mm.x, self.tool.tcp_mm.y, self.tool.tcp_mm.z],
            "true_flange": flange,
            "tcp_base_mm": [tcp.x, tcp.y, tcp.z],
            "camera_pose": self.camera.pose,
        })
    }

    /// The controller's own log of executed moves.
    pub fn move_log(&self) -> serde_json::Value {
        let c = self.lock();
        let moves: Vec<_> = c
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
