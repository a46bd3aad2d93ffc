//! The data the phases carry between the steps: what a centring is for ([`Goal`]), the
//! first and second stages' measurements ([`Stage1Pose`], [`Stage2`]) and the final
//! solution under verification ([`Solved`], [`Verify`]). The step modules (`centring`,
//! `stages`, `verify`, `finish`) all work on these types, so they live below them: no
//! step module imports another's types.

use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};
use tcpcal_calib::TcpEstimate;
use tcpcal_geometry::KukaFrame;

use super::{Calibrated, Meas, frame_from, rot_w};
use crate::types::{BoundTarget, StepName};

/// What a centred measurement is for, with what that step has measured so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) enum Goal {
    /// Centring after the camera base; `may_refine`: after the first planar moves, which
    /// are then repeated at the centre.
    Initial { may_refine: bool },
    /// First stage, after a rotation by `angle_deg` about the flange.
    Stage1 {
        pose: Box<Stage1Pose>,
        angle_deg: f64,
    },
    /// Second-stage orientation `index`, rotated by `angle_deg` about the TCP estimate.
    Stage2 {
        stage2: Box<Stage2>,
        index: usize,
        angle_deg: f64,
    },
}

impl Goal {
    /// The thesis step this centring belongs to.
    pub(super) fn step(&self) -> StepName {
        match self {
            Goal::Initial { .. } => StepName::Centring,
            Goal::Stage1 { .. } => StepName::FirstStage,
            Goal::Stage2 { .. } => StepName::SecondStage,
        }
    }

    /// The TCP estimate this step works with, if it has one yet.
    pub(super) fn tcp_mm(&self) -> Option<&Vector3<f64>> {
        match self {
            Goal::Stage2 { stage2, .. } => Some(&stage2.tcp_mm),
            Goal::Initial { .. } | Goal::Stage1 { .. } => None,
        }
    }
}

/// The first-stage poses measured so far (pose 1 centred, then pose 2 after z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(super) enum Stage1Pose {
    /// Rotating about z of `W_pi` from pose 1.
    Z { p1: Meas },
    /// Rotating about x of `W_pi` from pose 1; pose 2 is in.
    X { p1: Meas, p2: Meas },
}

impl Stage1Pose {
    /// True for the rotation about x (the second of the first stage).
    pub(super) fn about_x(&self) -> bool {
        matches!(self, Stage1Pose::X { .. })
    }

    pub(super) fn p1(&self) -> &Meas {
        match self {
            Stage1Pose::Z { p1 } | Stage1Pose::X { p1, .. } => p1,
        }
    }
}

/// Rotation axes of `W_pi` used by the stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub(super) enum AxisKind {
    /// The reference orientation of a pass (no rotation).
    Reference,
    /// About the optical axis.
    Z,
    /// About an image-plane axis (x of `W_pi`, turned by the pass angle).
    X,
    /// About the other image-plane axis.
    Y,
    /// About an axis halfway between the optical axis and an image-plane axis (issue 29):
    /// one view teaches the depth and a direction across the optical axis together, and
    /// turns the tool less out of the image plane than a turn about the image-plane axis
    /// alone, so it may go wider under the tilt limit.
    Mixed,
}

/// One planned second-stage orientation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(super) struct Planned {
    pub(super) pass: usize,
    pub(super) kind: AxisKind,
    /// +1 or -1.
    pub(super) sign: f64,
    /// Unit rotation axis in `W_pi`.
    pub(super) axis: [f64; 3],
}

/// What the second stage has: the rough TCP, the reference pose, the plan and what of it is
/// measured, the least-squares observations and the current TCP estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct Stage2 {
    /// The rough TCP of the first stage, flange frame, mm.
    pub(super) rough_mm: Vector3<f64>,
    /// Reference orientation (pose 1) and its translation centred by its pixel offset (4.15).
    pub(super) ref_rotation: Rotation3<f64>,
    pub(super) ref_translation: Vector3<f64>,
    pub(super) plan: Vec<Planned>,
    /// The centred measurement of each planned orientation and its angle, degrees.
    pub(super) done: Vec<Option<(Meas, f64)>>,
    pub(super) observations: Vec<Meas>,
    /// The TCP estimate rotated about, flange frame, mm.
    pub(super) tcp_mm: Vector3<f64>,
    /// Orientations of the plan requested (or refused at every angle): not chosen again.
    #[serde(default)]
    pub(super) tried: Vec<bool>,
    /// The 95 % bound of the latest least squares, mm.
    #[serde(default)]
    pub(super) bound95_mm: Option<f64>,
    /// The tool axis' 95 % bound from the same views, degrees: the second stage also waits
    /// for it (the progress estimate counts on it).
    #[serde(default)]
    pub(super) axis_bound95_deg: Option<f64>,
    /// The smallest TCP bound of the second stage so far, mm: its pace estimates the views
    /// left (one view that scatters raises the latest bound for a while, not the views
    /// needed).
    #[serde(default)]
    pub(super) best_bound95_mm: Option<f64>,
}

impl Stage2 {
    /// True when orientation `index` was requested or refused already.
    pub(super) fn was_tried(&self, index: usize) -> bool {
        self.tried.get(index).copied().unwrap_or(false)
            || self.done.get(index).is_some_and(Option::is_some)
    }

    /// Marks orientation `index` as requested or refused.
    pub(super) fn mark_tried(&mut self, index: usize) {
        if self.tried.len() < self.plan.len() {
            self.tried.resize(self.plan.len(), false);
        }
        if let Some(t) = self.tried.get_mut(index) {
            *t = true;
        }
    }

    /// Orientations measured so far.
    pub(super) fn measured_count(&self) -> usize {
        self.done.iter().flatten().count()
    }

    /// The reference pose: pose 1's orientation at its translation centred in the image.
    pub(super) fn reference_flange(&self) -> KukaFrame {
        KukaFrame::from_parts(&self.ref_rotation, &self.ref_translation)
    }

    /// The flange pose that turns the reference pose by `angle_deg` about `axis` (in
    /// `W_pi`) around the current TCP estimate.
    pub(super) fn about_tcp(&self, cal: &Calibrated, axis: &[f64; 3], angle_deg: f64) -> KukaFrame {
        let camera = &cal.camera;
        let (r_ref, t_ref) = (self.ref_rotation, self.ref_translation);
        let c = r_ref * self.tcp_mm + t_ref;
        let q = camera.rotation * rot_w(axis, angle_deg) * camera.rotation.inverse();
        frame_from(&(q * r_ref), &(c + q * (t_ref - c)))
    }
}

/// The second stage's final solution and the verification residuals so far.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct Solved {
    /// The second stage, its TCP estimate the final solution.
    pub(super) stage2: Stage2,
    /// The final least squares.
    pub(super) estimate: TcpEstimate,
    /// Image-plane motion of the tip after each verification rotation, mm.
    pub(super) residuals_mm: Vec<f64>,
    /// How the second stage ended against its target bound.
    pub(super) bound_target: BoundTarget,
    /// How far the arm's own kinematic errors can shift the TCP, mm (added to the bound).
    #[serde(default)]
    pub(super) arm_shift_mm: f64,
}

impl Solved {
    /// The result's 95 % bound: the least squares' and what the arm's errors can add.
    pub(super) fn bound95_mm(&self) -> f64 {
        self.estimate.bound95_mm + self.arm_shift_mm
    }
}

/// Verification rotation `index`, by `angle_deg`, in flight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct Verify {
    pub(super) solved: Box<Solved>,
    pub(super) index: usize,
    pub(super) angle_deg: f64,
}
