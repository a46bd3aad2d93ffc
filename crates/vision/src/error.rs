//! Errors of the vision crate: each names what went wrong and what the operator should do.

use thiserror::Error;

/// Why no tool tip could be found in an image.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum VisionError {
    /// The pixel buffer does not match the stated size.
    #[error(
        "image buffer has {len} bytes but {width} x {height} needs {}: the image is not decodable, check the file or camera format",
        width.saturating_mul(*height)
    )]
    InvalidBuffer {
        /// Stated width in pixels.
        width: usize,
        /// Stated height in pixels.
        height: usize,
        /// Actual buffer length in bytes.
        len: usize,
    },
    /// The image is too small to hold a tool silhouette.
    #[error(
        "image is {width} x {height} pixels, at least {min} x {min} are needed: use the full camera resolution"
    )]
    ImageTooSmall {
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
        /// Minimum side length in pixels.
        min: usize,
    },
    /// The histogram has only one mode: nothing dark in front of the backlight.
    #[error(
        "no dark object found (the gray-level histogram has a single peak): check that the backlight is on and the tool is in view"
    )]
    NoDarkObject,
    /// Tool and background differ by too few gray levels to separate them reliably.
    #[error(
        "contrast too low: tool and background differ by {contrast} gray levels, at least {min} are needed; increase the backlight or the exposure, or clean the lens"
    )]
    LowContrast {
        /// Distance between the two histogram peaks, gray levels.
        contrast: u32,
        /// Minimum distance required, gray levels.
        min: u32,
    },
    /// More than one separate dark object is in view.
    #[error(
        "{count} separate dark objects are in view, expected only the tool: remove other objects or dirt from the backlight"
    )]
    SeveralObjects {
        /// Number of significant dark objects found.
        count: usize,
    },
    /// Two or more dark objects enter the view like a tool: which one is the tool is unclear.
    #[error(
        "{count} tool-like dark objects enter the view, so the tool tip is ambiguous: remove the other object (fixture, cable) from the camera's view or move the tool away from it"
    )]
    TwoToolCandidates {
        /// Number of tool-like objects.
        count: usize,
    },
    /// The tool's silhouette merges with another object that ends in a tip of its own (a
    /// second tool, a fixture's corner): which tip is the tool's is unclear.
    #[error(
        "the tool's silhouette merges with another object that has a tip of its own ({notch_px} px deep notch between them), so the tool tip is ambiguous: remove the other object from the camera's view or move the tool away from it"
    )]
    TwoTipsInOneObject {
        /// Depth of the notch between the two tips along the tool direction, pixels.
        notch_px: usize,
    },
    /// The dark object does not reach any image border, so it is not a tool entering the view.
    #[error(
        "the dark object does not reach the image border, so it cannot be the tool entering the view: clean the backlight, or move the tool so its shank enters from one side"
    )]
    NotAtBorder,
    /// The tool crosses the image from one border to another: no tip in view.
    #[error(
        "the tool touches more than one image border, so no tip is in view: move the tool so that only its shank enters from one side and the tip is inside the image"
    )]
    NoTipInView,
    /// The tip is at or beyond the image border.
    #[error(
        "the tool tip is at or outside the image border: jog the tool so the tip moves towards the image centre"
    )]
    TipOutsideImage,
    /// The silhouette near the tip could not be measured (too few sub-pixel edge points).
    #[error(
        "the tip outline could not be measured ({reason}): check focus, backlight and that the tool is not too small in the image"
    )]
    TipNotMeasurable {
        /// What was missing.
        reason: &'static str,
    },
    /// A camera response the caller gave cannot be used.
    #[error(
        "the camera response is not usable: {what}; correct --camera-response (kind linear, gain, gamma, gamma_gain or table)"
    )]
    BadResponse {
        /// What is wrong with it.
        what: &'static str,
    },
    /// The background clips and too few edge points show how far.
    #[error(
        "the background is saturated and its edges do not show the camera's response: lower the exposure or the backlight until the background is below white, or give the camera's response"
    )]
    SaturatedBackground,
}
