//! Issue 25: the detector measures on the light, whatever the camera's response. Every tool
//! family, rendered by an independent renderer (tests/indep: blur in linear light, then the
//! sensor), under linear, overexposed (clipped after the blur), gamma-encoded, glare and
//! underexposed responses: no accepted tip farther from the truth than max(0.3 px, its 95 %
//! radius), at least 90 % accepted, accepted mean error below 0.1 px. Prints the table.
#![allow(clippy::expect_used, clippy::unwrap_used)]

mod indep;

use indep::cases::{
    ACCEPT_RADIUS95_PX, FAMILIES, RESPONSES, SLACK_PX, TUNED_SIZES, UNTUNED_SIZES, scene, told_of,
};
use indep::{Scene, Sensor, render};
use tcpcal_vision::{
    CameraResponse, ResponsePool, ResponseSource, TIP_95_FACTOR, VisionError, detect_on_light,
};

/// One cell of the table.
#[derive(Default)]
pub struct Cell {
    /// Renders.
    pub n: usize,
    /// Accepted detections (95 % radius within the procedure's default).
    pub accepted: usize,
    /// Sum and largest of the accepted tips' errors, px.
    pub sum: f64,
    /// See `sum`.
    pub max: f64,
    /// Accepted tips farther than max(0.3 px, their 95 % radius).
    pub wrong: Vec<String>,
    /// Why each refused render was refused (the detector's error, or the 95 % radius).
    pub refused: Vec<String>,
}

/// Detects the scene; records accepted, error, and whether a wrong tip was accepted.
pub fn check(
    sc: &Scene,
    source: &ResponseSource,
    cell: &mut Cell,
    label: &str,
) -> Option<CameraResponse> {
    let img = render(sc);
    cell.n += 1;
    let m = match detect_on_light(&img, source) {
        Ok(m) => m,
        Err(err) => {
            cell.refused.push(format!("seed {}: {err}", sc.seed));
            return None;
        }
    };
    let d = m.detection;
    let r95 = TIP_95_FACTOR * d.sigma_px;
    let e = libm::hypot(d.u - sc.tip.0, d.v - sc.tip.1);
    if r95 > ACCEPT_RADIUS95_PX {
        cell.refused.push(format!(
            "seed {}: 95 % radius {r95:.2} px (response edge sd {:.2} px, error {e:.2} px)",
            sc.seed, m.response.edge_shift_sd_px
        ));
        return Some(m.response.response);
    }
    cell.accepted += 1;
    cell.sum += e;
    cell.max = cell.max.max(e);
    if e > SLACK_PX.max(r95) {
        cell.wrong.push(format!(
            "{label} seed {}: error {e:.3} px, 95 % radius {r95:.3} px ({:?}, blur {:.2}, {}x{})",
            sc.seed, m.response.response, sc.blur_px, sc.width, sc.height
        ));
    }
    Some(m.response.response)
}

fn short(r: &CameraResponse) -> String {
    match r {
        CameraResponse::Linear => "lin".into(),
        CameraResponse::Gain(k) => format!("k{k:.2}"),
        CameraResponse::Gamma(g) => format!("g{g:.2}"),
        CameraResponse::GammaGain { gamma, gain } => format!("g{gamma:.2}k{gain:.2}"),
        CameraResponse::Table(_) => "table".into(),
    }
}

/// Where the table's detections take the response from.
#[derive(Clone, Copy, PartialEq)]
pub enum Told {
    /// Estimated from each image.
    Nothing,
    /// Told whole ([`told_of`] the sensor).
    Response,
    /// Told the gamma only (a camera that reports its tone curve, not how far its background
    /// clips): a pool of the one frame at that gamma ([`ResponsePool::with_gamma`]).
    Gamma,
}

/// The source of a sensor's detections under `told`.
fn source_of(sensor: Sensor, told: Told) -> ResponseSource {
    let gamma = match sensor {
        Sensor::Gamma { gamma, .. } => gamma,
        Sensor::Linear { .. } | Sensor::Glare { .. } => 1.0,
    };
    match told {
        Told::Nothing => ResponseSource::Estimate,
        Told::Response => ResponseSource::Told(told_of(sensor)),
        Told::Gamma => ResponseSource::Pooled(Box::new(
            ResponsePool::with_gamma(gamma).expect("a valid gamma"),
        )),
    }
}

/// Runs the table over `sizes` with `per_cell` renders per family and response, the
/// response estimated.
pub fn table(sizes: &[(usize, usize)], per_cell: u64, seed0: u64) -> Vec<(usize, usize, Cell)> {
    table_with(sizes, per_cell, seed0, Told::Nothing)
}

/// [`table`], with the response estimated or told as `told` says.
pub fn table_with(
    sizes: &[(usize, usize)],
    per_cell: u64,
    seed0: u64,
    told: Told,
) -> Vec<(usize, usize, Cell)> {
    let mut out = Vec::new();
    println!(
        "{:12} {:8} {:>9} {:>8} {:>8}  responses seen",
        "response", "family", "accepted", "mean px", "max px"
    );
    for (ri, &(rname, sensor)) in RESPONSES.iter().enumerate() {
        let source = source_of(sensor, told);
        for (fi, f) in FAMILIES.iter().enumerate() {
            let mut cell = Cell::default();
            let mut seen = Vec::new();
            for s in 0..per_cell {
                let seed = seed0 + 1000 * ri as u64 + 100 * fi as u64 + s;
                let sc = scene(f, sensor, seed, sizes);
                if let Some(r) = check(&sc, &source, &mut cell, &format!("{rname} {f}")) {
                    seen.push(short(&r));
                }
            }
            println!(
                "{:12} {:8} {:>4}/{:<4} {:>8.4} {:>8.4}  {}",
                rname,
                f,
                cell.accepted,
                cell.n,
                cell.sum / cell.accepted.max(1) as f64,
                cell.max,
                seen.join(" ")
            );
            for w in &cell.wrong {
                println!("    WRONG {w}");
            }
            for r in &cell.refused {
                println!("    refused {r}");
            }
            out.push((ri, fi, cell));
        }
    }
    out
}

/// Asserts the criteria over a table: no accepted wrong tip; per response and per
/// family at least 90 % accepted; accepted mean error below 0.1 px per response and family.
pub fn assert_criteria(cells: &[(usize, usize, Cell)]) {
    let wrong: Vec<&String> = cells.iter().flat_map(|c| &c.2.wrong).collect();
    assert!(wrong.is_empty(), "accepted wrong tips: {wrong:#?}");
    for (ri, (rname, _)) in RESPONSES.iter().enumerate() {
        let (n, a, sum) = cells
            .iter()
            .filter(|c| c.0 == ri)
            .fold((0, 0, 0.0), |acc, c| {
                (acc.0 + c.2.n, acc.1 + c.2.accepted, acc.2 + c.2.sum)
            });
        assert!(a as f64 >= 0.9 * n as f64, "{rname}: accepted {a}/{n}");
        assert!(
            sum / (a.max(1) as f64) < 0.1,
            "{rname}: mean {}",
            sum / a as f64
        );
    }
    for (fi, f) in FAMILIES.iter().enumerate() {
        let (n, a, sum) = cells
            .iter()
            .filter(|c| c.1 == fi)
            .fold((0, 0, 0.0), |acc, c| {
                (acc.0 + c.2.n, acc.1 + c.2.accepted, acc.2 + c.2.sum)
            });
        assert!(a as f64 >= 0.9 * n as f64, "{f}: accepted {a}/{n}");
        assert!(sum / a.max(1) as f64 <= 0.1, "{f}: mean {}", sum / a as f64);
    }
    for c in cells {
        let mean = c.2.sum / c.2.accepted.max(1) as f64;
        assert!(
            mean < 0.1,
            "{} {}: mean {mean}",
            RESPONSES[c.0].0,
            FAMILIES[c.1]
        );
    }
}

/// Responses (indices into [`RESPONSES`]) where no accepted tip may be wrong today: all of
/// them (veiling glare too, since the crossings follow the half level the halo lifts along
/// the outline: a 15 deg cone under a 12 % halo was 0.41 px off with a 95 % radius of 0.15 px).
const GUARDED: [usize; 8] = [0, 1, 2, 3, 4, 5, 6, 7];

/// The acceptance criteria on the tuned sizes (every family under every response).
/// Not met yet (overexposed 3x and sharp edges are refused rather than measured; thin
/// needles refused by the detector itself; glare and underexposure above): run with
/// `--ignored` for the table.
#[test]
#[ignore = "issue 25's acceptance criteria are not all met yet; prints the table"]
fn every_family_under_every_response() {
    let cells = table(&TUNED_SIZES, 6, 0);
    assert_criteria(&cells);
}

/// What holds today, on the tuned sizes: under linear, overexposed (1.6x, 3x), gamma (0.45,
/// 0.6), gamma with overexposure, veiling glare and underexposure, no accepted tip is farther from the truth than
/// max(0.3 px, its 95 % radius), and linear images keep today's accuracy (mean < 0.03 px).
#[test]
fn no_confident_wrong_tip_under_clipping_or_gamma() {
    let cells = table(&TUNED_SIZES, 6, 0);
    let wrong: Vec<&String> = cells
        .iter()
        .filter(|c| GUARDED.contains(&c.0))
        .flat_map(|c| &c.2.wrong)
        .collect();
    assert!(wrong.is_empty(), "accepted wrong tips: {wrong:#?}");
    let (a, sum) = cells
        .iter()
        .filter(|c| c.0 == 0)
        .fold((0, 0.0), |acc, c| (acc.0 + c.2.accepted, acc.1 + c.2.sum));
    assert!(
        sum / (a.max(1) as f64) < 0.03,
        "linear mean {}",
        sum / a as f64
    );
}

/// The acceptance criteria on the tuned sizes with the response told (the camera's
/// configured response, [`told_of`] the sensor): the detector still measures the blur and
/// the clipped step's position from the image.
#[test]
#[ignore = "issue 25's acceptance criteria with a told response (met; a minute of a core): prints the table"]
fn every_family_under_every_told_response() {
    let cells = table_with(&TUNED_SIZES, 6, 0, Told::Response);
    assert_criteria(&cells);
}

/// The acceptance criteria on the tuned sizes with the camera's gamma told and its gain
/// estimated ([`Told::Gamma`]): what a camera that reports `GammaEnable`/`Gamma` leaves.
#[test]
#[ignore = "issue 25's acceptance criteria with a told gamma; prints the table"]
fn every_family_under_every_response_told_gamma() {
    let cells = table_with(&TUNED_SIZES, 6, 0, Told::Gamma);
    assert_criteria(&cells);
}

/// Sizes, rolls and seeds the light stage was not tuned on (run with `--ignored`).
#[test]
#[ignore = "prints the table on untuned sizes; the criteria are not all met yet"]
fn untuned_sizes_and_rolls() {
    let cells = table(&UNTUNED_SIZES, 4, 500_000);
    assert_criteria(&cells);
}

/// [`untuned_sizes_and_rolls`] with the response told ([`told_of`] the sensor).
#[test]
#[ignore = "issue 25's criteria on untuned sizes with a told response (met; a minute of a core): prints the table"]
fn untuned_sizes_and_rolls_told() {
    let cells = table_with(&UNTUNED_SIZES, 4, 500_000, Told::Response);
    assert_criteria(&cells);
}

/// [`untuned_sizes_and_rolls`] with the camera's gamma told and its gain estimated.
#[test]
#[ignore = "prints the table on untuned sizes with a told gamma; the criteria are not all met yet"]
fn untuned_sizes_and_rolls_told_gamma() {
    let cells = table_with(&UNTUNED_SIZES, 4, 500_000, Told::Gamma);
    assert_criteria(&cells);
}

/// The bridge's call: the response of a gamma-encoded render is estimated near its gamma,
/// a told one is reported as told, and a linear render is linear.
#[test]
fn estimate_response_names_the_camera() {
    use tcpcal_vision::estimate_response;
    let sc = scene("cone30", RESPONSES[3].1, 11, &[(640, 480)]);
    let img = render(&sc);
    let r = estimate_response(&img, &ResponseSource::Estimate).expect("a response");
    match r.response {
        CameraResponse::Gamma(g) => assert!((g - 0.45).abs() < 0.05, "gamma {g}"),
        other => panic!("{other:?}"),
    }
    assert!(!r.told && r.saturated_share < 0.05);
    let told = ResponseSource::Told(CameraResponse::Gamma(0.45));
    let t = estimate_response(&img, &told).expect("a response");
    assert!(t.told && t.response == CameraResponse::Gamma(0.45));
    let lin = render(&scene("cone30", RESPONSES[0].1, 11, &[(640, 480)]));
    let l = estimate_response(&lin, &ResponseSource::Estimate).expect("a response");
    assert_eq!(l.response, CameraResponse::Linear);
}

/// Detects `sc` through `source` and asserts it is accepted (95 % radius within the
/// procedure's default) with its tip within that radius; `what` names it in a failure.
fn assert_measured(sc: &Scene, source: &ResponseSource, what: &str) -> tcpcal_vision::Measurement {
    let m = detect_on_light(&render(sc), source).expect("a tip");
    let d = &m.detection;
    let r95 = TIP_95_FACTOR * d.sigma_px;
    let e = libm::hypot(d.u - sc.tip.0, d.v - sc.tip.1);
    assert!(r95 <= ACCEPT_RADIUS95_PX, "{what}: 95 % radius {r95}");
    assert!(e <= r95, "{what}: error {e} beyond the 95 % radius {r95}");
    m
}

/// [`assert_measured`] on the scene `seed` of `family` at `sizes` under the sensor
/// `RESPONSES[k]`, its response told; returns the scene too.
fn assert_told_measured(
    family: &str,
    k: usize,
    seed: u64,
    sizes: &[(usize, usize)],
) -> (Scene, tcpcal_vision::Measurement) {
    let sensor = RESPONSES[k].1;
    let sc = scene(family, sensor, seed, sizes);
    let source = ResponseSource::Told(told_of(sensor));
    let m = assert_measured(&sc, &source, &format!("{family} {seed} {}", RESPONSES[k].0));
    (sc, m)
}

/// A needle whose end is too narrow for the corner margins to leave a straight front (8 px
/// wide under 2-2.5 px of blur, seeds of the table's linear needles) is measured as a
/// narrow flat end, within its 95 % radius, and accepted (it was refused before: its parallel
/// sides were taken for a cone's flanks meeting far outside the image).
#[test]
fn a_narrow_needle_end_under_strong_blur_is_measured() {
    for seed in [700, 701, 702] {
        let sc = scene("needle", RESPONSES[0].1, seed, &TUNED_SIZES);
        assert_measured(&sc, &ResponseSource::Estimate, &format!("seed {seed}"));
    }
}

/// Under a backlight overexposed 1.6x a needle's thin end has no straight edge with room for
/// the clipped step: the body behind it shows the response, and the step is refitted there
/// at the clip-clear level (it was refused as a saturated background before). Seeds of the
/// table's overexposed needles.
#[test]
fn an_overexposed_needle_is_measured_through_its_body() {
    for seed in [1702, 1704] {
        let sc = scene("needle", RESPONSES[1].1, seed, &TUNED_SIZES);
        let m = assert_measured(&sc, &ResponseSource::Estimate, &format!("seed {seed}"));
        assert!(m.response.saturated_share > 0.5, "seed {seed}: not clipped");
    }
}

/// Issue 25's pool: the frames of one run through a clipped, gamma-encoded camera (chisels
/// under gamma 0.45 overexposed 1.3x, where a frame's own estimate can leave a clipped step
/// too little in view to tell its response, and refuses its tip: the run's first, seed 0,
/// whose pool of one frame measures the doubt its grid leaves instead). Through the pool every accepted tip lies within max(0.3 px, its
/// 95 % radius), more of the run's frames are accepted than frame by frame, the pool's
/// gammas hold the camera's, and the pool survives a store (serde) as the procedure keeps it.
#[test]
fn a_run_pooled_through_a_clipped_gamma_camera_is_measured_and_never_wrong() {
    let sensor = RESPONSES[5].1;
    let mut pool = ResponsePool::new();
    let (mut alone, mut pooled) = (Cell::default(), Cell::default());
    for seed in 0..8 {
        let sc = scene("chisel", sensor, 52_000 + seed, &[(640, 480), (800, 600)]);
        check(&sc, &ResponseSource::Estimate, &mut alone, "alone");
        let img = render(&sc);
        pooled.n += 1;
        if let Ok(m) = pool.detect(&img) {
            let d = m.detection;
            let r95 = TIP_95_FACTOR * d.sigma_px;
            let e = libm::hypot(d.u - sc.tip.0, d.v - sc.tip.1);
            println!(
                "seed {seed}: error {e:.3} px, 95 % radius {r95:.3} px, {:?}",
                m.response.response
            );
            if r95 <= ACCEPT_RADIUS95_PX {
                pooled.accepted += 1;
                assert!(e <= SLACK_PX.max(r95), "seed {seed}: {e} px off, r95 {r95}");
            }
        }
    }
    println!(
        "accepted alone {}/{}, pooled {}/{}",
        alone.accepted, alone.n, pooled.accepted, pooled.n
    );
    assert!(alone.wrong.is_empty(), "{:?}", alone.wrong);
    assert!(pooled.accepted > alone.accepted);
    let r = pool.response().expect("a pooled response");
    assert!(r.gamma_range.0 <= 0.45 && 0.45 <= r.gamma_range.1, "{r:?}");
    let stored: ResponsePool =
        serde_json::from_str(&serde_json::to_string(&pool).unwrap()).unwrap();
    // (JSON keeps the sums to their last digit or so: the pooled response is what counts.)
    assert_eq!(stored.response(), pool.response());
    assert_eq!(stored.frames(), pool.frames());
}

/// A camera that reports its gamma (GigE `GammaEnable`/`Gamma`) but not how far its
/// background clips: the pool told that gamma ([`ResponsePool::with_gamma`]) estimates the
/// background's light alone. On the run of the test above every accepted tip lies within
/// max(0.3 px, its 95 % radius), six of eight are accepted (today 6: seeds 1 and 6 are
/// refused, 13-14 px off, as the end's fit goes, not the response), closer to the truth on
/// average than through the free pool (today 0.008 against 0.142 px), the pool keeps the
/// told gamma and finds the gain, and a store (serde) keeps the gamma.
#[test]
fn a_pool_told_the_gamma_measures_the_gain_and_is_never_wrong() {
    let sensor = RESPONSES[5].1;
    let mut told = ResponsePool::with_gamma(0.45).expect("a valid gamma");
    let mut free = ResponsePool::new();
    let (mut n_told, mut n_free) = ((0, 0.0), (0, 0.0));
    for seed in 0..8 {
        let sc = scene("chisel", sensor, 52_000 + seed, &[(640, 480), (800, 600)]);
        let img = render(&sc);
        for (pool, n) in [(&mut told, &mut n_told), (&mut free, &mut n_free)] {
            let Ok(m) = pool.detect(&img) else { continue };
            let d = m.detection;
            let r95 = TIP_95_FACTOR * d.sigma_px;
            let e = libm::hypot(d.u - sc.tip.0, d.v - sc.tip.1);
            println!(
                "seed {seed}: error {e:.3} px, 95 % radius {r95:.3} px, {:?} edge {:.3}",
                m.response.response, m.response.edge_shift_sd_px
            );
            if r95 <= ACCEPT_RADIUS95_PX {
                n.0 += 1;
                n.1 += e;
                assert!(e <= SLACK_PX.max(r95), "seed {seed}: {e} px off, r95 {r95}");
            }
        }
    }
    let mean = |n: (usize, f64)| n.1 / n.0.max(1) as f64;
    println!(
        "accepted told gamma {}/8 (mean {:.3} px), free pool {}/8 (mean {:.3} px)",
        n_told.0,
        mean(n_told),
        n_free.0,
        mean(n_free)
    );
    assert!(n_told.0 >= 6, "told gamma accepted {}", n_told.0);
    assert!(
        mean(n_told) < mean(n_free),
        "told {n_told:?}, free {n_free:?}"
    );
    let r = told.response().expect("a pooled response");
    assert_eq!(r.gamma_range, (0.45, 0.45));
    let (lo, hi) = r.gain_range.expect("a clipped run");
    assert!(lo <= 1.3 && 1.3 <= hi, "{r:?}");
    assert!(matches!(r.response, CameraResponse::GammaGain { gamma, .. } if gamma == 0.45));
    let stored: ResponsePool =
        serde_json::from_str(&serde_json::to_string(&told).unwrap()).unwrap();
    assert_eq!(stored.told_gamma(), Some(0.45));
    assert_eq!(stored.response(), told.response());
    assert!(ResponsePool::with_gamma(0.0).is_err());
}

/// A chisel whose front is short beside its blur (6.9-11 px half widths under 1.1-2.4 px of
/// blur: the corner margins leave fewer than six front points) is measured as a chisel,
/// within its 95 % radius, through the middle of its front between the converging flanks
/// (it was taken for a cone whose flanks meet 19-26 px beyond the front, and refused).
/// Where that middle holds fewer than six points (5405: a 14 px front under 2.2 px of blur,
/// 12.7 px short of the cone's apex) the front is taken square to the flanks' bisector.
/// Scenes of the tables' chisels, linear.
#[test]
fn a_chisel_with_a_short_front_is_measured_as_a_chisel() {
    for seed in [2402, 4400, 7403, 5405] {
        let sc = scene("chisel", RESPONSES[0].1, seed, &TUNED_SIZES);
        assert_measured(&sc, &ResponseSource::Estimate, &format!("seed {seed}"));
    }
}

/// A needle whose thin wire (6 px under 2.1 px of blur, lifted towards white by gamma 0.45)
/// drops out of the coarse silhouette leaves the fit on its body's end, 92 px short of the
/// wire's: the wire, dark ahead of that end, makes the tip's radius at least its length, so
/// it is refused, told the response or not (it was accepted with a 95 % radius of 0.07 px).
#[test]
fn a_wire_beyond_the_fitted_end_is_never_taken_for_the_end() {
    let sc = scene("needle", RESPONSES[3].1, 6700, &TUNED_SIZES);
    let img = render(&sc);
    for source in [
        ResponseSource::Estimate,
        ResponseSource::Told(told_of(RESPONSES[3].1)),
    ] {
        let Ok(m) = detect_on_light(&img, &source) else {
            continue;
        };
        let d = m.detection;
        let r95 = TIP_95_FACTOR * d.sigma_px;
        let e = libm::hypot(d.u - sc.tip.0, d.v - sc.tip.1);
        assert!(
            r95 > ACCEPT_RADIUS95_PX || e <= SLACK_PX.max(r95),
            "error {e} px accepted with a 95 % radius of {r95} px"
        );
    }
}

/// Told the gain of a backlight overexposed 1.6x, the edges' half light shows below white:
/// where the tip window's edges are too short to refit the clipped step (a ball's cap, a
/// needle's wire), the outline is located at the told half light instead (both were refused
/// as "a saturated background" though the response was told). Accepted, within the radius.
#[test]
fn a_told_gain_locates_a_short_clipped_edge_at_its_half_light() {
    for (family, seed) in [("ball", 1602), ("needle", 1700)] {
        let (_, m) = assert_told_measured(family, 1, seed, &TUNED_SIZES);
        assert!(
            m.response.saturated_share > 0.5,
            "{family} {seed}: not clipped"
        );
    }
}

/// A needle's wire whose step to the wider body the blur rounds (the inside corner fills over
/// two blur sigmas, so on a 1 px grid the wire's width is no longer parallel in the last
/// bins before the step) keeps its fit window on the wire: the wire's end is measured, within
/// its 95 % radius (the window reached over the body, whose end face was fitted 41-48 px
/// short of the wire's, and refused). Scenes of the tables' needles.
#[test]
fn a_wire_whose_step_to_the_body_the_blur_rounds_is_measured() {
    for (seed, k) in [(703, 0), (703, 3), (2704, 2)] {
        assert_told_measured("needle", k, seed, &TUNED_SIZES);
    }
}

/// A wire narrower than the corner margin (7 px under 2.1 px of blur: three sigmas and a
/// pixel on each side) has sides that left each other out as corners; parallel, they bend
/// nothing across it, so they are kept away from the front only and the wire's end is
/// measured as a narrow flat end, within its 95 % radius (it was refused: "the flanks of the
/// tip could not be fitted"). So is a wire about as wide as the margin (7.7 px under 2.2 px:
/// untuned scene 504700), whose sides left each other out in part, all but seven points.
#[test]
fn a_wire_narrower_than_the_corner_margin_is_measured() {
    for (k, seed, sizes) in [
        (0, 6700, &TUNED_SIZES),
        (7, 6700, &TUNED_SIZES),
        (4, 504_700, &UNTUNED_SIZES),
    ] {
        assert_told_measured("needle", k, seed, sizes);
    }
}

/// Under a 12 % veiling halo a wide flat end's front is lifted less in its middle than at its
/// corners (5 grey levels across a 160 px front), which the half level's trend along the axis
/// cannot follow: each crossing moves onto its own half level, and the end is measured within
/// its 95 % radius (it was 0.22 px back along the axis with a 95 % radius of 0.06 px). A scene
/// of the untuned told table.
#[test]
fn a_flat_front_under_glare_is_located_on_its_own_half_level() {
    let (sc, m) = assert_told_measured("flat", 6, 506_303, &UNTUNED_SIZES);
    let d = m.detection;
    let e = libm::hypot(d.u - sc.tip.0, d.v - sc.tip.1);
    assert!(e < 0.05, "error {e} px");
}

/// Under a background at 22 % of full scale (56 grey levels of contrast) one crossing's
/// normal, from a few pixels' differences, scatters by 7 deg and more: a fifth of a 45 deg
/// cone's flank points turned within 30 deg of the axis and made a flat front, and the tip
/// came out 22.6 px off (a chisel's 10.6 px), refused. A point is the front's only when its
/// neighbours' normals agree: both measured within their 95 % radius. Scenes of the tables.
#[test]
fn a_low_contrast_flank_is_not_taken_for_a_front() {
    for (family, seed) in [("cone45", 7205), ("chisel", 7405)] {
        assert_told_measured(family, 7, seed, &TUNED_SIZES);
    }
}

/// A fit whose tip lands far outside the image while the silhouette's end lies well inside
/// it (a needle's wire under a 3x clipped background whose narrow end could not be fitted:
/// its parallel sides met as a cone's flanks 5700 px away) is refused as an end no model
/// fits, not with "jog the tool towards the image centre", which would send the operator
/// after a tool that is already there. A scene of the untuned told table.
#[test]
fn a_fit_far_outside_an_end_in_view_is_not_a_tool_to_jog() {
    let sensor = RESPONSES[2].1;
    let sc = scene("needle", sensor, 504_700, &UNTUNED_SIZES);
    let source = ResponseSource::Told(told_of(sensor));
    match detect_on_light(&render(&sc), &source) {
        Err(VisionError::TipNotMeasurable { .. }) => {}
        Ok(m) => {
            let d = m.detection;
            let e = libm::hypot(d.u - sc.tip.0, d.v - sc.tip.1);
            assert!(e <= TIP_95_FACTOR * d.sigma_px, "error {e} px accepted");
        }
        Err(other) => panic!("refused as {other:?}"),
    }
}
