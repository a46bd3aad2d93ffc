//! Numbers as the controller holds them: a KRL REAL is 32 bit, so every number the PC
//! writes is checked (and the motion check run) on the value the controller will store.

use tcpcal_geometry::{KukaFrame, wrap_deg};

use super::format_real;

/// How far a number written to the controller may be from the 32-bit KRL REAL the
/// controller stores after parsing it (mm or degrees).
pub const KRL_REAL_TOLERANCE: f64 = 1e-3;

/// Largest magnitude of any number the PC writes to the controller (mm or degrees): no cell
/// coordinate, axis or angle comes near it, and a client that sends more means something
/// else than it says (3.6e9 deg).
pub const KRL_REAL_MAX: f64 = 1e5;

/// The value a 32-bit KRL REAL holds after the controller parses `v` as we write it, or
/// why `v` cannot be sent: not finite, beyond a REAL, or changed by more than
/// [`KRL_REAL_TOLERANCE`] (3.6e9 deg is stored up to 128 deg off).
pub fn krl_real(v: f64, what: &str) -> Result<f64, String> {
    if !v.is_finite() {
        return Err(format!("{what} = {v} is not a finite number"));
    }
    if v.abs() > KRL_REAL_MAX {
        return Err(format!(
            "{what} = {v:e} is beyond +-{KRL_REAL_MAX:e}: no coordinate or angle of a cell is that large"
        ));
    }
    let stored = format_real(v)
        .parse::<f32>()
        .map_err(|e| format!("{what} = {v} cannot be written as a KRL REAL: {e}"))?;
    if !stored.is_finite() {
        return Err(format!(
            "{what} = {v:e} does not fit a KRL REAL (32 bit, at most about 3.4e38)"
        ));
    }
    let back = f64::from(stored);
    if (back - v).abs() > KRL_REAL_TOLERANCE {
        return Err(format!(
            "{what} = {v} would be stored as {back} by the controller (KRL REAL is 32 bit); send mm and degrees of a cell, not {v:e}"
        ));
    }
    Ok(back)
}

/// An angle of a pose or frame as the controller will hold it, in (-180, 180].
pub fn krl_angle(v: f64, what: &str) -> Result<f64, String> {
    let raw = krl_real(v, what)?;
    krl_real(wrap_deg(raw), what)
}

/// A pose or frame as the controller will hold it (angles in (-180, 180]).
pub fn krl_frame(f: &KukaFrame, what: &str) -> Result<KukaFrame, String> {
    Ok(KukaFrame::new(
        krl_real(f.x, &format!("{what} X"))?,
        krl_real(f.y, &format!("{what} Y"))?,
        krl_real(f.z, &format!("{what} Z"))?,
        krl_angle(f.a, &format!("{what} A"))?,
        krl_angle(f.b, &format!("{what} B"))?,
        krl_angle(f.c, &format!("{what} C"))?,
    ))
}

/// True when two frames agree within the KRL REAL tolerance (angles compared wrapped).
pub fn frames_match(a: &KukaFrame, b: &KukaFrame) -> bool {
    let lin = [(a.x, b.x), (a.y, b.y), (a.z, b.z)];
    let ang = [(a.a, b.a), (a.b, b.b), (a.c, b.c)];
    lin.iter().all(|(x, y)| (x - y).abs() <= KRL_REAL_TOLERANCE)
        && ang
            .iter()
            .all(|(x, y)| wrap_deg(x - y).abs() <= KRL_REAL_TOLERANCE)
}

/// The largest per-axis difference of two axis sets and the axis (1..6) where it occurs.
pub fn axes_apart(a: &[f64; 6], b: &[f64; 6]) -> (usize, f64) {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .enumerate()
        .fold((1, 0.0), |m, (i, d)| if d > m.1 { (i + 1, d) } else { m })
}

/// A frame in words for operator messages (mm and degrees, 3 decimals).
pub fn fmt_frame(f: &KukaFrame) -> String {
    format!(
        "X {:.3} Y {:.3} Z {:.3} A {:.3} B {:.3} C {:.3}",
        f.x, f.y, f.z, f.a, f.b, f.c
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn krl_reals_that_a_controller_cannot_hold_are_refused() {
        assert_eq!(krl_real(620.5, "X"), Ok(620.5));
        assert!(krl_real(1e308, "A").is_err());
        assert!(krl_real(3.6e9, "A").is_err());
        // Below the magnitude limit, but a 32-bit REAL rounds it by ~0.004.
        assert!(krl_real(70000.004, "X").is_err());
        assert!(krl_real(f64::NAN, "A").is_err());
        assert!(krl_real(f64::INFINITY, "A").is_err());
        // 650.1 is stored as the nearest f32: the check must use exactly that value.
        let stored = krl_real(650.1, "X").unwrap_or(0.0);
        assert_eq!(stored, f64::from(650.1f32));
        assert_eq!(krl_angle(540.0, "A"), Ok(180.0));
        assert_eq!(krl_angle(-180.0, "A"), Ok(180.0));
        assert_eq!(krl_angle(-190.0, "A"), Ok(170.0));
        assert!(krl_angle(3.6e9, "A").is_err());
    }

    #[test]
    fn frames_match_wraps_angles_and_axes_apart_names_the_axis() {
        let a = KukaFrame::new(1.0, 2.0, 3.0, 180.0, 0.0, 0.0);
        let b = KukaFrame::new(1.0, 2.0, 3.0, -180.0, 0.0, 0.0);
        assert!(frames_match(&a, &b));
        assert!(!frames_match(
            &a,
            &KukaFrame::new(1.1, 2.0, 3.0, 180.0, 0.0, 0.0)
        ));
        assert_eq!(
            axes_apart(&[0.0; 6], &[0.0, 0.0, 0.5, 0.0, -1.0, 0.0]),
            (5, 1.0)
        );
    }
}
