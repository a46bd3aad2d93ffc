//! tcpcal-vision: finds the tool tip in a backlit camera image (thesis chapter 3), to
//! sub-pixel accuracy, natively and in wasm32.
//!
//! Pure: no I/O, clocks, threads or unseeded randomness; transcendental functions come from
//! the pure-Rust `libm`, so results are bit-identical natively and in wasm32.
//!
//! - [`detect()`] / [`detect_with_debug`]: image -> [`Detection`] (tip u, v in pixels,
//!   sub-pixel; tool direction in degrees; confidence), or a [`VisionError`] that tells the
//!   operator what to do. The debug variant also returns the binary, edge and skeleton images.
//! - The thesis' steps, each on its own: [`histogram`] (3.2.1-3.2.2: histogram, valley
//!   threshold, binarisation), [`filters`] (3.2.3-3.2.5: Gaussian, Sobel, Canny),
//!   [`thinning`] (3.2.7-3.2.8: Golay elements, flag matrix), plus [`components`] and
//!   [`fit`]; the direction and tip of 3.3 are the detector's own (a coarse grid, the end
//!   families' fits).
//! - [`response`]: the camera's response (told, or estimated from the image's edges), through
//!   which edges are located on the light ([`detect_on_light`]).
//! - [`synth`]: the renderer (exact area coverage, blur, noise) and the test-image
//!   generator with exactly known tips; used by the tests and by the digital twin.
//!
//! Image coordinates: u to the right, v down, origin at the top-left corner; pixel (i, j)
//! covers [i, i+1) x [j, j+1), so its centre is (i + 0.5, j + 0.5).

pub mod error;
pub mod image;
pub mod synth;

pub use error::VisionError;
pub use image::GrayImage;

mod beyond;
mod coarse;
pub mod components;
mod debug;
pub mod detect;
mod drift;
mod endfit;
pub mod filters;
pub mod fit;
mod geom;
mod grid;
mod guards;
pub mod histogram;
mod light;
pub mod mask;
mod outline;
mod prepare;
mod profile;
pub mod response;
mod select;
mod spread;
mod stem;
pub mod thinning;

pub use detect::{
    BallEnd, DebugImages, Detection, Measurement, TIP_95_FACTOR, TipKind, detect, detect_on_light,
    detect_with_debug, estimate_response,
};
pub use mask::Mask;
pub use response::{
    CameraResponse, PooledResponse, ResponseEvidence, ResponsePool, ResponseReport, ResponseSource,
};
