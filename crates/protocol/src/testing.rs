//! Fixtures for the tests of the crates that store or show the light of a run (the
//! `testing` feature; never in a shell): one plausible [`LightSummary`] instead of a copy
//! of its fields in every test file (`duplicates` listed protocol's image.rs and web's
//! tools.rs).

use crate::image::LightSummary;

/// The light after a backlight check on the twin's overexposed ball cell: exposure
/// 2793 us at gain 0, no gamma, nothing saturated, tool at 25 and background at 214.
/// A test changes what it looks at with struct update syntax.
pub fn light_summary() -> LightSummary {
    LightSummary {
        exposure_us: Some(2793.0),
        gain: Some(0.0),
        gamma: None,
        saturated_share: 0.0,
        tool_level: Some(25),
        background_level: 214,
    }
}
