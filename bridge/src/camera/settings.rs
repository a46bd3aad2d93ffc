//! The camera's settings as a machine-vision engineer sets them: the GenICam standard
//! features ([`Feature`]) read and set through one trait, implemented by the GigE camera
//! (Aravis), the twin's camera (onto its response) and absent for sources that cannot be
//! set (folder, V4L2, the test pattern).

use tcpcal_protocol::image::{CameraSettings, Feature, FeatureReading, FeatureState, FeatureValue};

/// Why a setting could not be changed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SettingError {
    /// The camera does not have the feature.
    #[error("the camera has no {}", .0.genicam_name())]
    Absent(Feature),
    /// The feature exists but cannot be set (locked, or the source cannot be controlled).
    #[error("{} cannot be set on this camera: change it on the camera or the light itself", .0.genicam_name())]
    ReadOnly(Feature),
    /// The value is of the wrong kind or outside the camera's range.
    #[error("{} cannot take {value}: {why}", feature.genicam_name())]
    BadValue {
        /// Which feature.
        feature: Feature,
        /// The value refused.
        value: FeatureValue,
        /// Why.
        why: String,
    },
    /// The camera refused or failed the write.
    #[error("setting {} failed: {message}", feature.genicam_name())]
    Device {
        /// Which feature.
        feature: Feature,
        /// The camera's words.
        message: String,
    },
}

/// A camera whose features can be read and (some) set.
pub trait CameraControls {
    /// What the camera offers of `feature` now.
    fn read(&mut self, feature: Feature) -> FeatureState;
    /// Sets `feature` to `value`.
    fn set(&mut self, feature: Feature, value: &FeatureValue) -> Result<(), SettingError>;
    /// The pixel formats the camera offers (empty when it does not say).
    fn pixel_formats(&mut self) -> Vec<String> {
        Vec::new()
    }
    /// Frames already queued when a setting changes, exposed with the old settings (a
    /// check drops them before measuring).
    fn frames_to_settle(&self) -> usize {
        0
    }
}

/// Every feature of `controls`, as a report lists them.
pub fn read_all(controls: &mut dyn CameraControls) -> CameraSettings {
    CameraSettings {
        features: Feature::ALL
            .into_iter()
            .map(|feature| FeatureReading {
                feature,
                state: controls.read(feature),
            })
            .collect(),
        pixel_formats: controls.pixel_formats(),
    }
}

/// Bits of the frames the bridge streams and the detector measures on (mono8 today): a
/// deeper pixel format is chosen only when the frames can carry it.
pub const FRAME_BITS: u32 = 8;

/// The pixel format to stream among `offered`: the deepest mono format whose bits the
/// frames carry (Mono16, then Mono12, then Mono10, then Mono8), `None` without a mono one.
pub fn choose_pixel_format(offered: &[String], frame_bits: u32) -> Option<String> {
    const BY_DEPTH: [(&str, u32); 4] =
        [("Mono16", 16), ("Mono12", 12), ("Mono10", 10), ("Mono8", 8)];
    BY_DEPTH
        .iter()
        .filter(|(_, bits)| *bits <= frame_bits)
        .find(|(name, _)| offered.iter().any(|o| o == name))
        .map(|(name, _)| (*name).to_string())
}

/// A number from a value, or the error saying it is not one.
pub fn number(feature: Feature, value: &FeatureValue) -> Result<f64, SettingError> {
    match value {
        FeatureValue::Number(x) if x.is_finite() => Ok(*x),
        other => Err(SettingError::BadValue {
            feature,
            value: other.clone(),
            why: "a finite number is needed".into(),
        }),
    }
}

/// A flag from a value, or the error saying it is not one.
pub fn flag(feature: Feature, value: &FeatureValue) -> Result<bool, SettingError> {
    match value {
        FeatureValue::Flag(b) => Ok(*b),
        other => Err(SettingError::BadValue {
            feature,
            value: other.clone(),
            why: "on or off is needed".into(),
        }),
    }
}

/// `x` when inside `min..=max`, else the error naming the range.
pub fn within(feature: Feature, x: f64, min: f64, max: f64) -> Result<f64, SettingError> {
    if (min..=max).contains(&x) {
        Ok(x)
    } else {
        Err(SettingError::BadValue {
            feature,
            value: FeatureValue::Number(x),
            why: format!("the camera accepts {min}..{max}"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_deepest_mono_format_the_frames_carry_is_chosen() {
        let offered: Vec<String> = ["BayerRG8", "Mono8", "Mono16"].map(String::from).into();
        assert_eq!(choose_pixel_format(&offered, 8).as_deref(), Some("Mono8"));
        assert_eq!(choose_pixel_format(&offered, 16).as_deref(), Some("Mono16"));
        let twelve: Vec<String> = ["Mono8", "Mono12"].map(String::from).into();
        assert_eq!(choose_pixel_format(&twelve, 16).as_deref(), Some("Mono12"));
        assert_eq!(choose_pixel_format(&["RGB8".to_string()], 16), None);
    }

    #[test]
    fn values_of_the_wrong_kind_or_range_are_refused() {
        assert!(number(Feature::Gain, &FeatureValue::Flag(true)).is_err());
        assert!(flag(Feature::GammaEnable, &FeatureValue::Number(1.0)).is_err());
        assert!(within(Feature::ExposureTime, 5.0, 10.0, 100.0).is_err());
        assert_eq!(within(Feature::ExposureTime, 50.0, 10.0, 100.0), Ok(50.0));
    }
}
