//! `--camera-response`: what the integrator knows of the camera's response, told to the
//! detector instead of estimating it per image. Short forms `linear`, `gain:1.6`,
//! `gamma:0.45`, `gamma:0.45,gain:1.3`, or the JSON of `tcpcal detect --camera-response`
//! (`{"kind":"gamma","value":0.45}`, a `table` of 256 light values only this way).

use tcpcal_vision::CameraResponse;

/// Why a `--camera-response` value cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ResponseArgError {
    /// Not one of the forms.
    #[error(
        "--camera-response {0:?} is not a response: write linear, gain:1.6, gamma:0.45, gamma:0.45,gain:1.3 or the JSON of tcpcal detect ({{\"kind\":\"gamma\",\"value\":0.45}})"
    )]
    Form(String),
    /// A number that is not one.
    #[error("--camera-response: {what} {text:?} is not a number")]
    Number {
        /// Which parameter.
        what: &'static str,
        /// What was given.
        text: String,
    },
    /// The parameters are out of range.
    #[error("--camera-response: {0}")]
    Invalid(String),
}

/// Parses a `--camera-response` value and checks its parameters.
pub fn parse_response(text: &str) -> Result<CameraResponse, ResponseArgError> {
    let text = text.trim();
    let response = if text.starts_with('{') {
        serde_json::from_str(text).map_err(|e| {
            ResponseArgError::Invalid(format!(
                "not a response ({e}); write e.g. '{{\"kind\":\"gamma\",\"value\":0.45}}'"
            ))
        })?
    } else {
        short_form(text)?
    };
    response
        .validate()
        .map_err(|e| ResponseArgError::Invalid(e.to_string()))?;
    Ok(response)
}

fn short_form(text: &str) -> Result<CameraResponse, ResponseArgError> {
    let mut gamma = None;
    let mut gain = None;
    let mut linear = false;
    for part in text.split(',').map(str::trim) {
        match part.split_once(':') {
            _ if part.eq_ignore_ascii_case("linear") => linear = true,
            Some((key, value)) if key.eq_ignore_ascii_case("gamma") && gamma.is_none() => {
                gamma = Some(number("gamma", value)?);
            }
            Some((key, value)) if key.eq_ignore_ascii_case("gain") && gain.is_none() => {
                gain = Some(number("gain", value)?);
            }
            _ => return Err(ResponseArgError::Form(text.to_string())),
        }
    }
    match (linear, gamma, gain) {
        (true, None, None) => Ok(CameraResponse::Linear),
        (false, None, Some(k)) => Ok(CameraResponse::Gain(k)),
        (false, Some(g), None) => Ok(CameraResponse::Gamma(g)),
        (false, Some(g), Some(k)) => Ok(CameraResponse::GammaGain { gamma: g, gain: k }),
        _ => Err(ResponseArgError::Form(text.to_string())),
    }
}

fn number(what: &'static str, text: &str) -> Result<f64, ResponseArgError> {
    text.trim().parse().map_err(|_| ResponseArgError::Number {
        what,
        text: text.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_forms_and_json_parse() {
        assert_eq!(parse_response("linear"), Ok(CameraResponse::Linear));
        assert_eq!(
            parse_response("gamma:0.45"),
            Ok(CameraResponse::Gamma(0.45))
        );
        assert_eq!(parse_response("gain:1.6"), Ok(CameraResponse::Gain(1.6)));
        assert_eq!(
            parse_response("gamma:0.45,gain:1.3"),
            Ok(CameraResponse::GammaGain {
                gamma: 0.45,
                gain: 1.3
            })
        );
        assert_eq!(
            parse_response(r#"{"kind":"gamma","value":0.5}"#),
            Ok(CameraResponse::Gamma(0.5))
        );
    }

    #[test]
    fn bad_values_say_what_to_write() {
        let e = |t: &str| {
            parse_response(t)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        assert!(
            e("gama:0.45").contains("write linear, gain:1.6"),
            "{}",
            e("gama:0.45")
        );
        assert!(e("gamma:abc").contains("gamma \"abc\" is not a number"));
        assert!(
            e("gamma:-1").contains("gamma must be in (0, 5]"),
            "{}",
            e("gamma:-1")
        );
        assert!(e("gain:0").contains("positive"), "{}", e("gain:0"));
        assert!(e("linear,gamma:0.45").contains("is not a response"));
        assert!(e("{\"kind\":\"table\",\"value\":[0.0,1.0]}").contains("256"));
        assert!(e("{nope").contains("not a response"));
    }
}
