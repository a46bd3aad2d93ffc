#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use super::*;
use crate::scene::default_flange_pose;

const REFERENCE: &str = r#"{
  "description": "reference",
  "seed": 7,
  "camera": {
    "width_px": 2048, "height_px": 2048, "focal_px": 11471.86,
    "aim": { "target_mm": [650, 0, 450], "direction": [0, 1, 0], "distance_mm": 240.909 }
  },
  "tool": { "family": "cone", "tcp_mm": [4.11, -21.95, 187.58], "rod_diameter_mm": 8, "half_angle_deg": 30 },
  "start": { "tcp": { "x": 650, "y": 0, "z": 450, "a": 0, "b": 180, "c": 0 } }
}"#;

fn with(patch: impl Fn(&mut serde_json::Value)) -> Result<CellConfig, DescError> {
    let mut v: serde_json::Value = serde_json::from_str(REFERENCE).unwrap();
    patch(&mut v);
    CellDesc::from_json(&v.to_string())?.to_config()
}

fn invalid_field(r: Result<CellConfig, DescError>) -> (String, String) {
    match r {
        Err(DescError::Invalid { field, message }) => (field, message),
        other => panic!("expected a range error, got {other:?}"),
    }
}

#[test]
fn the_reference_description_is_the_default_cell() {
    let c = CellDesc::from_json(REFERENCE).unwrap().to_config().unwrap();
    let d = CellConfig::default_cell(7);
    assert_eq!(c.seed, 7);
    assert_eq!(c.tool, d.tool);
    let (p, q) = (c.camera.pose, d.camera.pose);
    // The description gives the distance to the thousandth of a mm.
    assert!((p.translation() - q.translation()).norm() < 1e-3, "{p:?}");
    assert!(p.rotation().angle_to(&q.rotation()) < 1e-9, "{p:?}");
    assert_eq!((c.camera.cu_px, c.camera.cv_px), (1024.0, 1024.0));
    // The TCP is where the start asks for, the tool axis pointing down.
    let tip = c.tool.tcp_base(&c.start_flange);
    assert!((tip - Vector3::new(650.0, 0.0, 450.0)).norm() < 1e-9);
    let axis = c.start_flange.rotation() * c.tool.axis_mm();
    assert!((axis + Vector3::z()).norm() < 1e-9, "{axis}");
    // The default cell's flange has its +Z down instead: the same tip.
    let tip_d = d.tool.tcp_base(&default_flange_pose(&d.tool));
    assert!((tip - tip_d).norm() < 1e-9);
}

#[test]
fn unknown_fields_and_bad_syntax_are_refused_by_name() {
    let e = with(|v| v["camera"]["k3"] = 0.1.into()).unwrap_err();
    assert!(e.to_string().contains("unknown field `k3`"), "{e}");
    let e = with(|v| v["tool"]["family"] = "spoon".into()).unwrap_err();
    assert!(e.to_string().contains("spoon"), "{e}");
    let e = CellDesc::from_json("{").unwrap_err();
    assert!(matches!(e, DescError::Syntax(_)), "{e}");
}

#[test]
fn values_out_of_range_name_the_field_and_the_range() {
    let (f, m) = invalid_field(with(|v| v["camera"]["k1"] = 3.0.into()));
    assert_eq!(f, "camera.k1");
    assert!(m.contains("is 3") && m.contains("-1 to 1"), "{m}");
    let (f, m) = invalid_field(with(|v| v["camera"]["width_px"] = 20.into()));
    assert_eq!(f, "camera.width_px");
    assert!(m.contains("64 to 8192"), "{m}");
    let (f, _) = invalid_field(with(|v| v["tool"]["half_angle_deg"] = 80.0.into()));
    assert_eq!(f, "tool.half_angle_deg");
    let (f, m) = invalid_field(with(|v| {
        v["robot"] = serde_json::json!({"link_mm": [0, 0, 9, 0, 0, 0]});
    }));
    assert_eq!(f, "robot.link_mm[2]");
    assert!(m.contains("-5 to 5"), "{m}");
    let (f, _) = invalid_field(with(|v| {
        v["camera"]["pose"] = serde_json::json!({"x": 0, "y": 0, "z": 0, "a": 0, "b": 0, "c": 0});
    }));
    assert_eq!(f, "camera");
}

#[test]
fn a_family_gets_exactly_its_own_dimensions() {
    let (f, m) = invalid_field(with(|v| v["tool"]["family"] = "flat".into()));
    assert_eq!(f, "tool.half_angle_deg");
    assert!(m.contains("does not belong"), "{m}");
    let (f, m) = invalid_field(with(|v| v["tool"]["family"] = "chisel".into()));
    assert_eq!(f, "tool.end_diameter_mm");
    assert!(m.contains("required"), "{m}");
    let c = with(|v| {
        v["tool"] = serde_json::json!({"family": "torch", "tcp_mm": [0, 0, 300],
            "rod_diameter_mm": 16, "wire_diameter_mm": 1.2, "stickout_mm": 15});
    })
    .unwrap();
    assert_eq!(
        c.tool.tip,
        TipGeometry::Torch {
            wire_diameter_mm: 1.2,
            stickout_mm: 15.0
        }
    );
}

#[test]
fn a_bent_neck_gives_the_end_section_its_own_axis() {
    let c = with(|v| {
        v["tool"]["tcp_mm"] = serde_json::json!([110.0, 0.0, 290.526]);
        v["tool"]["axis"] =
            serde_json::json!({"tilt_deg": 30, "azimuth_deg": 0, "section_length_mm": 220});
    })
    .unwrap();
    let a = c.tool.axis_mm();
    assert!(
        (a - Vector3::new(0.5, 0.0, 0.75_f64.sqrt())).norm() < 1e-12,
        "{a}"
    );
    // The start puts the tool axis (not the flange axis) down.
    let down = c.start_flange.rotation() * a;
    assert!((down + Vector3::z()).norm() < 1e-9, "{down}");
}

#[test]
fn an_aimed_camera_sees_its_target_at_the_principal_point_and_rolls() {
    let c = with(|v| {
        v["camera"]["principal_point_px"] = serde_json::json!([1000.0, 1100.0]);
        v["camera"]["aim"]["direction"] = serde_json::json!([0.4, 0.9, -0.3]);
        v["camera"]["aim"]["roll_deg"] = 90.0.into();
    })
    .unwrap();
    let (u, v) = c.camera.project(&Vector3::new(650.0, 0.0, 450.0)).unwrap();
    assert!(
        (u - 1000.0).abs() < 1e-6 && (v - 1100.0).abs() < 1e-6,
        "{u} {v}"
    );
    // Rolled 90 deg: a point above the target (base +Z) appears to the left of it... or
    // right, by the sign convention: u turns towards v, so "up" (-v) becomes -u.
    let (u2, v2) = c.camera.project(&Vector3::new(650.0, 0.0, 451.0)).unwrap();
    assert!(u2 < u - 10.0 && (v2 - v).abs() < 15.0, "{u2} {v2}");
}

#[test]
fn start_axes_and_second_tool_and_effects_convert() {
    let c = with(|v| {
        v["start"] = serde_json::json!({"axes_deg": [0.0, -90.0, 90.0, 0.0, 30.0, 0.0]});
        v["second_tool_offset_mm"] = serde_json::json!([12, 0, 0]);
        v["image"] = serde_json::json!({"vignetting": 0.3, "clutter": [
            {"speck": {"center_px": [10, 10], "diameter_px": 6}}]});
    })
    .unwrap();
    let axes = c.start_axes().unwrap();
    let want = [0.0, -90.0, 90.0, 0.0, 30.0, 0.0];
    assert!(
        axes.iter().zip(want).all(|(a, w)| (a - w).abs() < 1e-9),
        "{axes:?}"
    );
    let second = c.effects.second_tool.unwrap();
    assert!((second.x - c.start_flange.x - 12.0).abs() < 1e-9);
    assert_eq!(c.effects.clutter.len(), 1);
    assert_eq!(c.effects.vignetting, 0.3);
}

#[test]
fn a_camera_response_converts_and_absent_is_linear() {
    use crate::response::{CameraResponse, Glare, ToneCurve};
    let plain = with(|_| {}).unwrap();
    assert_eq!(plain.effects.response, CameraResponse::default());
    assert!(plain.effects.is_none());
    let c = with(|v| {
        v["camera"]["response"] = serde_json::json!({"gain": 2.0, "gamma": 0.45,
            "glare": {"share": 0.12, "sigma_px": 150}});
    })
    .unwrap();
    assert_eq!(
        c.effects.response,
        CameraResponse {
            gain: 2.0,
            curve: ToneCurve::Gamma(0.45),
            glare: Some(Glare {
                share: 0.12,
                sigma_px: 150.0
            }),
        }
    );
    let lut =
        with(|v| v["camera"]["response"] = serde_json::json!({"lut": [0, 180, 255]})).unwrap();
    assert_eq!(
        lut.effects.response.curve,
        ToneCurve::Lut(vec![0.0, 180.0, 255.0])
    );
    // Spelled out as the identity, the response is the linear one.
    let identity =
        with(|v| v["camera"]["response"] = serde_json::json!({"gain": 1, "gamma": 1})).unwrap();
    assert!(identity.effects.response.is_linear());
}

#[test]
fn a_bad_camera_response_names_the_field_and_what_is_allowed() {
    let bad = |r: serde_json::Value| invalid_field(with(|v| v["camera"]["response"] = r.clone()));
    let (f, m) = bad(serde_json::json!({"gain": 0}));
    assert_eq!(f, "camera.response.gain");
    assert!(m.contains("is 0") && m.contains("0.05 to 20"), "{m}");
    let (f, m) = bad(serde_json::json!({"gamma": 5}));
    assert_eq!(f, "camera.response.gamma");
    assert!(m.contains("0.2 to 3"), "{m}");
    let (f, m) = bad(serde_json::json!({"gamma": 0.45, "lut": [0, 255]}));
    assert_eq!(f, "camera.response");
    assert!(m.contains("both `gamma` and `lut`"), "{m}");
    let (f, m) = bad(serde_json::json!({"lut": [0, 200, 150, 255]}));
    assert_eq!(f, "camera.response.lut[2]");
    assert!(m.contains("must not decrease"), "{m}");
    let (f, m) = bad(serde_json::json!({"lut": [0, 300]}));
    assert_eq!(f, "camera.response.lut[1]");
    assert!(m.contains("0 to 255"), "{m}");
    let (f, m) = bad(serde_json::json!({"lut": [10]}));
    assert_eq!(f, "camera.response.lut (entries)");
    assert!(m.contains("2 to 4096"), "{m}");
    let (f, m) = bad(serde_json::json!({"glare": {"share": 0.8, "sigma_px": 100}}));
    assert_eq!(f, "camera.response.glare.share");
    assert!(m.contains("0 to 0.5"), "{m}");
    let (f, _) = bad(serde_json::json!({"glare": {"share": 0.1, "sigma_px": 1}}));
    assert_eq!(f, "camera.response.glare.sigma_px");
    // An unknown field lists the allowed ones.
    let e = with(|v| v["camera"]["response"] = serde_json::json!({"gama": 0.45})).unwrap_err();
    let text = e.to_string();
    assert!(
        text.contains("unknown field `gama`") && text.contains("`gamma`") && text.contains("`lut`"),
        "{text}"
    );
    let e = with(|v| v["camera"]["response"] = serde_json::json!({"gamma": "0.45"})).unwrap_err();
    assert!(matches!(e, DescError::Syntax(_)), "{e}");
}
