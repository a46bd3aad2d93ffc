//! The scenes of the light tests (shared by tests/light_response.rs and tests/cut_views.rs):
//! tool families, camera responses, random poses.
#![allow(dead_code)]

use super::{End, Rng, Scene, Sensor};
use tcpcal_vision::CameraResponse;

/// A detection is accepted when its 95 % radius is at most this (the procedure's default
/// `max_tip_radius95_px`).
pub const ACCEPT_RADIUS95_PX: f64 = 1.0;
/// An accepted tip may be off by max(this, its 95 % radius).
pub const SLACK_PX: f64 = 0.3;

/// The image sizes the light stage was tuned on (the tuned tables' and the single scenes'
/// of the tests below).
pub const TUNED_SIZES: [(usize, usize); 3] = [(480, 360), (640, 480), (800, 600)];
/// The sizes of the untuned tables (the light stage was not tuned on them).
pub const UNTUNED_SIZES: [(usize, usize); 3] = [(1024, 768), (1600, 1200), (720, 540)];

/// The responses of the table, plus linear.
pub const RESPONSES: [(&str, Sensor); 8] = [
    ("linear", Sensor::Linear { exposure: 0.86 }),
    ("over 1.6x", Sensor::Linear { exposure: 1.6 }),
    ("over 3x", Sensor::Linear { exposure: 3.0 }),
    (
        "gamma 0.45",
        Sensor::Gamma {
            exposure: 0.93,
            gamma: 0.45,
        },
    ),
    (
        "gamma 0.6",
        Sensor::Gamma {
            exposure: 0.93,
            gamma: 0.6,
        },
    ),
    (
        "g 0.45 1.3x",
        Sensor::Gamma {
            exposure: 1.3,
            gamma: 0.45,
        },
    ),
    (
        "glare 12%",
        Sensor::Glare {
            exposure: 0.86,
            share: 0.12,
            sigma_px: 40.0,
        },
    ),
    ("under 22%", Sensor::Linear { exposure: 0.22 }),
];

/// The families: name and a random end of it at scale `k` (1: the middle size).
pub const FAMILIES: [&str; 9] = [
    "cone15", "cone30", "cone45", "flat", "chisel", "rounded", "ball", "needle", "torch",
];

/// A random end of family `f`.
pub fn end_of(f: &str, rng: &mut Rng, k: f64) -> End {
    match f {
        "cone15" => End::Cone {
            half_deg: 15.0,
            r: k * rng.range(25.0, 60.0),
        },
        "cone30" => End::Cone {
            half_deg: 30.0,
            r: k * rng.range(25.0, 60.0),
        },
        "cone45" => End::Cone {
            half_deg: 45.0,
            r: k * rng.range(25.0, 60.0),
        },
        "flat" => End::Flat {
            r: k * rng.range(15.0, 50.0),
        },
        "chisel" => {
            let r = k * rng.range(30.0, 60.0);
            End::Chisel {
                half_deg: rng.range(18.0, 35.0),
                r,
                f: rng.range(0.2, 0.5) * r,
            }
        }
        "rounded" => End::Rounded {
            r: k * rng.range(15.0, 45.0),
        },
        "ball" => {
            let r = k * rng.range(18.0, 40.0);
            End::Ball {
                r,
                stem: rng.range(0.4, 0.7) * r,
            }
        }
        "needle" => End::Wire {
            r: rng.range(3.0, 6.0),
            len: k * rng.range(40.0, 80.0),
            body: k * rng.range(18.0, 35.0),
        },
        _ => End::Wire {
            r: rng.range(4.0, 7.0),
            len: k * rng.range(60.0, 110.0),
            body: k * rng.range(45.0, 70.0),
        },
    }
}

/// A random scene of family `f` under `sensor`: size, scale, roll, blur, noise and levels
/// drawn from `seed`.
pub fn scene(f: &str, sensor: Sensor, seed: u64, sizes: &[(usize, usize)]) -> Scene {
    let mut rng = Rng(seed ^ 0x5EED_0025);
    let (w, h) = sizes[(rng.next() % sizes.len() as u64) as usize];
    let k = w.min(h) as f64 / 480.0;
    let end = end_of(f, &mut rng, k);
    Scene {
        width: w,
        height: h,
        end,
        tip: (
            w as f64 * rng.range(0.35, 0.65),
            h as f64 * rng.range(0.35, 0.65),
        ),
        dir_deg: rng.range(0.0, 360.0),
        tool_light: rng.range(0.03, 0.10),
        blur_px: rng.range(0.7, 2.5),
        noise_grey: rng.range(0.5, 2.0),
        sensor,
        seed,
        crop: None,
    }
}

/// The response an integrator who knows the sensor tells the detector (veiling glare is the
/// lens's, not the camera's: a glare sensor is told linear, as sim's cells are).
pub fn told_of(sensor: Sensor) -> CameraResponse {
    match sensor {
        Sensor::Linear { exposure } if exposure > 1.0 => CameraResponse::Gain(exposure),
        Sensor::Linear { .. } | Sensor::Glare { .. } => CameraResponse::Linear,
        Sensor::Gamma { exposure, gamma } if exposure > 1.0 => CameraResponse::GammaGain {
            gamma,
            gain: exposure,
        },
        Sensor::Gamma { gamma, .. } => CameraResponse::Gamma(gamma),
    }
}
