//! Issue 14: accuracy per tool family over sizes, blur levels, directions, entry borders and
//! noise seeds, with the reported sigma checked against the true error.

use tcpcal_vision::synth::{
    Clutter, Family, RenderParams, TipShape, ToolSpec, family_case, render_scene,
};
use tcpcal_vision::{TIP_95_FACTOR, detect};

/// Sensor sizes of the matrix (issue 14: 640 x 480 to 2448 x 2048, non-square included).
const SIZES: [(usize, usize); 3] = [(640, 480), (1280, 1024), (2448, 2048)];
/// Blur levels, px (up to the detector's largest, 3 px).
const BLURS: [f64; 3] = [0.5, 1.5, 3.0];

struct Stats {
    n: usize,
    sum: f64,
    max: f64,
    covered: usize,
    silent: Vec<String>,
    failed: Vec<String>,
    flagged: usize,
}

/// A detection with a larger sigma counts as flagged (rejected by a consumer), px.
const ACCEPT_SIGMA_PX: f64 = 0.5;

fn run(family: Family, seeds: u64) -> Stats {
    let mut st = Stats {
        n: 0,
        sum: 0.0,
        max: 0.0,
        covered: 0,
        silent: Vec::new(),
        failed: Vec::new(),
        flagged: 0,
    };
    for (k, &(w, h)) in SIZES.iter().enumerate() {
        for (b, &blur) in BLURS.iter().enumerate() {
            for s in 0..seeds {
                let seed = 100 * k as u64 + 10 * b as u64 + s;
                let c = family_case(family, w, h, seed, Some(blur));
                match detect(&c.test.image) {
                    Ok(d) => {
                        let e =
                            ((d.u - c.test.tip.0).powi(2) + (d.v - c.test.tip.1).powi(2)).sqrt();
                        if d.sigma_px > ACCEPT_SIGMA_PX {
                            // Flagged as unreliable: a consumer rejects it (no silent error).
                            st.flagged += 1;
                            continue;
                        }
                        st.n += 1;
                        st.sum += e;
                        st.max = st.max.max(e);
                        if e <= TIP_95_FACTOR * d.sigma_px {
                            st.covered += 1;
                        } else if e > 1.0 {
                            st.silent.push(format!(
                                "{w}x{h} blur {blur} seed {seed}: {e} px, sigma {}",
                                d.sigma_px
                            ));
                        }
                    }
                    Err(e) => st
                        .failed
                        .push(format!("{w}x{h} blur {blur} seed {seed}: {e}")),
                }
            }
        }
    }
    println!(
        "{:8} n {:3} mean {:.4} px max {:.4} px coverage {}/{} failures {} flagged {} silent {}",
        family.name(),
        st.n,
        st.sum / st.n.max(1) as f64,
        st.max,
        st.covered,
        st.n,
        st.failed.len(),
        st.flagged,
        st.silent.len()
    );
    st
}

/// Most renders of a family that may be refused or flagged (sigma above
/// [`ACCEPT_SIGMA_PX`]), of 27: a wire leaving the view apart from its nozzle (two objects),
/// needle ends cut by the border under 3 px blur, chisels whose short edge is blurred.
const MAX_NOT_ACCEPTED: usize = 4;

/// Every family: accurate, the reported sigma covers the true error as a 95 % bound in at
/// least 90 % of the accepted renders, no silent wrong tip, few refusals.
#[test]
fn families_accuracy_and_sigma() {
    let all: Vec<(Family, Stats)> = Family::ALL.into_iter().map(|f| (f, run(f, 3))).collect();
    for (f, st) in all {
        assert!(st.silent.is_empty(), "{:?}: {:#?}", f, st.silent);
        assert!(
            st.failed.len() + st.flagged <= MAX_NOT_ACCEPTED,
            "{:?}: flagged {}, failed {:#?}",
            f,
            st.flagged,
            st.failed
        );
        assert!(
            st.sum / st.n as f64 <= 0.05,
            "{:?}: mean {}",
            f,
            st.sum / st.n as f64
        );
        assert!(
            st.covered as f64 >= 0.9 * st.n as f64,
            "{:?}: coverage {}/{}",
            f,
            st.covered,
            st.n
        );
    }
}

/// Apex bias of a cone over the blur levels: the mean error stays <= 0.05 px, and every
/// direction of this sharp 15 deg cone is detected.
#[test]
fn cone_apex_bias_across_blur() {
    for blur in [0.5, 1.0, 2.0, 3.0] {
        let (mut du, mut dv, mut n) = (0.0, 0.0, 0.0);
        for k in 0..8 {
            let spec = ToolSpec {
                tip_u: 400.3 + k as f64 * 0.13,
                tip_v: 300.7,
                direction_deg: 15.0 + 40.0 * k as f64,
                width_px: 160.0,
                shape: TipShape::Cone {
                    half_angle_deg: 15.0,
                },
            };
            let p = RenderParams {
                blur_sigma_px: blur,
                noise_sigma: 1.0,
                seed: k,
                ..RenderParams::default()
            };
            let t = render_scene(800, 600, Some(&spec), &[], &p);
            let d = match detect(&t.image) {
                Ok(d) => d,
                Err(e) => panic!("blur {blur} direction {}: {e:?}", spec.direction_deg),
            };
            // Bias along the tool axis (inside the apex is negative).
            let a = spec.direction_deg.to_radians();
            du += (d.u - t.tip.0) * libm::cos(a) + (d.v - t.tip.1) * libm::sin(a);
            dv += (d.u - t.tip.0).abs() + (d.v - t.tip.1).abs();
            n += 1.0;
        }
        println!(
            "blur {blur}: axial bias {:.4} px, mean |du|+|dv| {:.4}",
            du / n,
            dv / n
        );
        assert!((du / n).abs() <= 0.05, "blur {blur}: bias {}", du / n);
    }
}

/// Border-touching fixtures and cables and specks near the flank are ignored.
#[test]
fn clutter_is_ignored() {
    let spec = ToolSpec {
        tip_u: 420.0,
        tip_v: 260.0,
        direction_deg: 90.0,
        width_px: 90.0,
        shape: TipShape::Cone {
            half_angle_deg: 25.0,
        },
    };
    let cases: Vec<(&str, Vec<Clutter>)> = vec![
        (
            "cable across a corner",
            vec![Clutter::Bar {
                from: (-20.0, 380.0),
                to: (120.0, 500.0),
                width_px: 14.0,
            }],
        ),
        (
            "fixture along the bottom",
            vec![Clutter::Bar {
                from: (-10.0, 470.0),
                to: (200.0, 470.0),
                width_px: 40.0,
            }],
        ),
        (
            "cable crossing the view",
            vec![Clutter::Bar {
                from: (100.0, -10.0),
                to: (60.0, 490.0),
                width_px: 10.0,
            }],
        ),
        (
            "specks near a flank",
            vec![
                Clutter::Speck {
                    center: (470.0, 200.0),
                    diameter_px: 10.0,
                },
                Clutter::Speck {
                    center: (380.0, 230.0),
                    diameter_px: 6.0,
                },
            ],
        ),
    ];
    for (name, clutter) in cases {
        let p = RenderParams {
            blur_sigma_px: 1.2,
            noise_sigma: 1.5,
            seed: 3,
            ..RenderParams::default()
        };
        let t = render_scene(640, 480, Some(&spec), &clutter, &p);
        let d = detect(&t.image).unwrap_or_else(|e| panic!("{name}: {e}"));
        let e = ((d.u - t.tip.0).powi(2) + (d.v - t.tip.1).powi(2)).sqrt();
        println!("{name}: error {e:.4} px sigma {:.4}", d.sigma_px);
        assert!(e < 0.1 || e <= TIP_95_FACTOR * d.sigma_px, "{name}: {e} px");
    }
}
