//! Issue 25: the shipped cells seen through a camera response (`cells/response/`). Every view
//! of their tool, at the start and turned as the calibration turns it, is refused by the
//! detector or gives a tip within its own 95 % radius of the truth (or 0.3 px of it): never
//! a confident wrong tip, the failure that reaches the TCP as a bias along the tool axis
//! with a bound that does not know it.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use nalgebra::Vector3;
use tcpcal_procedure::config::DEFAULT_MAX_TIP_RADIUS95_PX;
use tcpcal_sim::tool::TipGeometry;
use tcpcal_sim::{Cell, CellConfig, CellDesc};
use tcpcal_vision::{TIP_95_FACTOR, detect};

/// An accepted tip this close to the truth is never called wrong, px (issue 25's bar for
/// its renders: max(0.3 px, the 95 % radius)).
const TOLERATED_PX: f64 = 0.3;

fn response_cells() -> Vec<(String, CellConfig)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../cells/response");
    let mut out: Vec<(String, CellConfig)> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .map(|p| {
            let desc = CellDesc::from_json(&std::fs::read_to_string(&p).unwrap()).unwrap();
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, desc.to_config().unwrap())
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// The detection of the view of `cfg`: `None` when refused, else the distance to the truth
/// (the TCP's projection; a ball's sphere centre) and the 95 % radius, px.
fn seen(cfg: CellConfig) -> Option<(f64, f64)> {
    seen_with(cfg, |img| detect(img).ok())
}

/// [`seen`], the tip found by `find`.
fn seen_with(
    cfg: CellConfig,
    find: impl FnOnce(&tcpcal_vision::GrayImage) -> Option<tcpcal_vision::Detection>,
) -> Option<(f64, f64)> {
    let ball_radius = ball_radius_of(&cfg);
    let truth = truth_of(&cfg);
    let mut cell = Cell::new(cfg).unwrap();
    let d = find(&cell.grab(None))?;
    let (u, v, sigma) = match (&d.ball, ball_radius) {
        (Some(b), Some(_)) => (b.u, b.v, b.sigma_px),
        _ => (d.u, d.v, d.sigma_px),
    };
    let r95 = TIP_95_FACTOR * sigma;
    (r95 <= DEFAULT_MAX_TIP_RADIUS95_PX)
        .then(|| (((u - truth.0).powi(2) + (v - truth.1).powi(2)).sqrt(), r95))
}

/// A ball end's radius, mm (`None` for other ends).
fn ball_radius_of(cfg: &CellConfig) -> Option<f64> {
    match cfg.tool.tip {
        TipGeometry::Ball { diameter_mm } => Some(diameter_mm / 2.0),
        _ => None,
    }
}

/// Where the view of `cfg` shows the TCP (a ball's sphere centre), px.
fn truth_of(cfg: &CellConfig) -> (f64, f64) {
    truth_in(&Cell::new(cfg.clone()).unwrap(), ball_radius_of(cfg))
}

/// Where `cell`, its robot where it is now, shows the TCP (the sphere centre of a ball of
/// `ball_radius` mm), px in the full image.
fn truth_in(cell: &Cell, ball_radius: Option<f64>) -> (f64, f64) {
    let axis = cell.true_flange().to_isometry().rotation * cell.true_tool_axis();
    let truth_base = cell.true_tcp_base_mm() - axis * ball_radius.unwrap_or(0.0);
    cell.camera().project(&truth_base).unwrap()
}

/// Prints an accepted view's error and radius, and records it in `wrong` when it lies
/// beyond max(its 95 % radius, [`TOLERATED_PX`]).
fn judge(view: &str, e: f64, r95: f64, wrong: &mut Vec<String>) {
    println!("{view}: {e:.3} px off, 95 % radius {r95:.3} px");
    if e > r95.max(TOLERATED_PX) {
        wrong.push(format!("{view}: {e:.3} px off, r95 {r95:.3}"));
    }
}

/// The views of the tests below, turned as the calibration turns the tool.
const TURNS: [(f64, f64, f64, f64); 5] = [
    (1.0, 0.0, 0.0, 0.0),
    (1.0, 0.0, 0.0, 22.5),
    (1.0, 0.0, 0.0, -22.5),
    (0.0, 1.0, 0.0, 15.0),
    (1.0, 1.0, 0.0, -20.0),
];

/// A camera that reports its gamma (GigE `GammaEnable`/`Gamma`; 1 for a linear one) and
/// leaves its gain to the image: each cell's views through one pool told that gamma
/// ([`tcpcal_vision::ResponsePool::with_gamma`], the run's earlier views pooled) are
/// refused or within their 95 % radius (or 0.3 px), and more are accepted than estimated
/// frame by frame (today 58 against 39 of 65; refused: the 3x cone's five, whose sharp
/// step shows under 1.5 px of itself, and two of the 2x flat's; the lookup-table cell is
/// left out, as no gamma tells its tone curve).
#[test]
fn views_through_a_pool_told_the_gamma_are_refused_or_within_their_radius() {
    let (mut told, mut alone, mut views) = (0, 0, 0);
    let mut wrong = Vec::new();
    for (name, base) in response_cells() {
        let Some(gamma) = base.reported_gamma() else {
            continue;
        };
        let mut pool = tcpcal_vision::ResponsePool::with_gamma(gamma).unwrap();
        for (k, &(x, y, z, deg)) in TURNS.iter().enumerate() {
            let mut cfg =
                base.clone()
                    .with_start_offset(Vector3::zeros(), Vector3::new(x, y, z), deg);
            cfg.seed = base.seed + 50 + k as u64;
            views += 1;
            alone += usize::from(seen(cfg.clone()).is_some());
            if let Some((e, r95)) = seen_with(cfg, |img| pool.detect(img).ok().map(|m| m.detection))
            {
                told += 1;
                judge(&format!("{name} turned {deg} deg"), e, r95, &mut wrong);
            }
        }
    }
    println!("told the gamma: {told} of {views} views accepted, estimated alone {alone}");
    assert!(wrong.is_empty(), "silently wrong: {wrong:#?}");
    assert!(told > alone, "told the gamma {told}, alone {alone}");
}

/// Every view estimated frame by frame (no pool, nothing told): refused or within its
/// radius (today 44 of 70 accepted; the 3 mm flat end tilted 22.5 deg was 0.87 px off at
/// an r95 of 0.85 px before its slanted face's centre was corrected for perspective, now
/// 0.08 px).
#[test]
fn every_view_through_a_response_cell_is_refused_or_within_its_95_radius() {
    let mut wrong = Vec::new();
    let mut accepted = 0;
    let mut views = 0;
    for (name, base) in response_cells() {
        for (k, &(x, y, z, deg)) in TURNS.iter().enumerate() {
            let mut cfg =
                base.clone()
                    .with_start_offset(Vector3::zeros(), Vector3::new(x, y, z), deg);
            cfg.seed = base.seed + 50 + k as u64;
            views += 1;
            match seen(cfg) {
                None => println!("{name} turned {deg} deg: refused"),
                Some((e, r95)) => {
                    accepted += 1;
                    judge(&format!("{name} turned {deg} deg"), e, r95, &mut wrong);
                }
            }
        }
    }
    println!("{accepted} of {views} views accepted");
    assert!(wrong.is_empty(), "silently wrong: {wrong:#?}");
}

/// The response an integrator tells (`ProcedureConfig::camera_response`) reaches the
/// detector: the backlight overexposed 1.5x, which the detector refuses when it must
/// estimate the response from each sharp image, calibrates within the shipped cells' bar.
#[test]
fn a_told_response_calibrates_the_overexposed_cell() {
    let (_, base) = response_cells()
        .into_iter()
        .find(|(n, _)| n == "cone30_overexposed_1.5x.json")
        .expect("the cell");
    let told = base.told_response();
    assert_eq!(told, tcpcal_vision::CameraResponse::Gain(1.5));
    let run = |response: Option<tcpcal_vision::CameraResponse>| {
        let cfg = tcpcal_procedure::ProcedureConfig {
            camera_response: response,
            ..tcpcal_procedure::ProcedureConfig::default()
        };
        let mut twin = tcpcal_sim::Driver::new(base.clone()).expect("twin");
        let truth = twin.true_tcp_mm();
        let mut p = tcpcal_procedure::Procedure::new(cfg);
        let rep = tcpcal_sim::run(&mut p, &mut twin).expect("driver");
        rep.outcome.map(|r| {
            let e =
                nalgebra::Vector3::new(r.tool.x - truth.x, r.tool.y - truth.y, r.tool.z - truth.z);
            (e.norm(), r.bound95_mm)
        })
    };
    let (err, bound) = run(Some(told)).expect("a told response calibrates");
    println!("told: error {err:.4} mm, bound {bound:.4} mm");
    assert!(err < 0.05, "error {err} mm");
    // Estimated per image, the same cell is refused rather than biased.
    if let Ok((e, b)) = run(None) {
        assert!(
            e <= b.max(0.05),
            "estimated: error {e} mm beyond bound {b} mm"
        );
    }
}

/// Development aid (issue 25): every view of the response cells, per frame the estimate's
/// and the told gamma's pool's response, the pool's gain range, the edge doubt and the true
/// error. `DIAG_CELL=needle cargo test -p tcpcal-sim --release --test response_cells diag --
/// --ignored --nocapture`; `DIAG_PGM_DIR=/tmp/x` also writes each view as a PGM.
#[test]
#[ignore = "a development aid: prints per view"]
fn diag_views() {
    use tcpcal_vision::{ResponseSource, detect_on_light};
    let only = std::env::var("DIAG_CELL").unwrap_or_default();
    let dir = std::env::var("DIAG_PGM_DIR").ok();
    for (name, base) in response_cells() {
        if !name.contains(&only) {
            continue;
        }
        let gamma = base.reported_gamma();
        let mut pool = gamma.map(|g| tcpcal_vision::ResponsePool::with_gamma(g).unwrap());
        let seeds: u64 = std::env::var("DIAG_SEEDS").map_or(0, |v| v.parse().unwrap());
        let views: Vec<(usize, u64)> = if seeds > 0 {
            // The start view of the runs of `tcpcal simulate --cell` (their random start).
            (0..seeds).map(|s| (0, base.seed + s)).collect()
        } else {
            (0..TURNS.len())
                .map(|k| (k, base.seed + 50 + k as u64))
                .collect()
        };
        for (k, seed) in views {
            let (x, y, z, deg) = TURNS[k];
            let mut cfg =
                base.clone()
                    .with_start_offset(Vector3::zeros(), Vector3::new(x, y, z), deg);
            cfg.seed = seed;
            if seeds > 0 {
                cfg =
                    tcpcal_sim::study::cell_config_on(&base, tcpcal_sim::StudyKind::Accuracy, seed);
                pool = gamma.map(|g| tcpcal_vision::ResponsePool::with_gamma(g).unwrap());
                println!("seed {seed}");
            }
            let mut img = None;
            let show =
                |tag: &str, m: Option<tcpcal_vision::Measurement>, e: Option<(f64, f64)>| match (
                    m, e,
                ) {
                    (Some(m), Some((e, r95))) => println!(
                        "{name} {deg:>5}: {tag:9} err {e:.3} r95 {r95:.3} sigma {:.3} \
                         edge_sd {:.3} blur {:.2} {:?} tip {:.3},{:.3} dir {:.1}",
                        m.detection.sigma_px,
                        m.response.edge_shift_sd_px,
                        m.response.blur_px,
                        m.response.response,
                        m.detection.u,
                        m.detection.v,
                        m.detection.direction_deg
                    ),
                    (Some(m), None) => println!(
                        "{name} {deg:>5}: {tag:9} refused sigma {:.3} edge_sd {:.3} {:?}",
                        m.detection.sigma_px, m.response.edge_shift_sd_px, m.response.response
                    ),
                    (None, _) => println!("{name} {deg:>5}: {tag:9} error"),
                };
            let run = |src: &ResponseSource| {
                let mut got = None;
                let e = seen_with(cfg.clone(), |im| {
                    let m = detect_on_light(im, src)
                        .map_err(|e| println!("    {e}"))
                        .ok();
                    got = m.clone();
                    m.map(|m| m.detection)
                });
                (got, e)
            };
            let (m, e) = run(&ResponseSource::Estimate);
            show("estimate", m, e);
            let (m, e) = run(&ResponseSource::Told(base.told_response()));
            show("told", m, e);
            if let Some(pool) = pool.as_mut() {
                let mut got = None;
                let e = seen_with(cfg.clone(), |im| {
                    img = Some(im.clone());
                    let m = pool.detect(im).map_err(|e| println!("    {e}")).ok();
                    got = m.clone();
                    m.map(|m| m.detection)
                });
                let pr = pool.response();
                show("pool", got, e);
                if let Some(pr) = pr {
                    println!(
                        "    pool {} frames: {:?} gain range {:?}",
                        pr.frames, pr.response, pr.gain_range
                    );
                }
            }
            if let (Some(d), Some(im)) = (&dir, &img) {
                let p = format!("{d}/{}_{k}_{seed}.pgm", name.trim_end_matches(".json"));
                std::fs::write(&p, im.to_pgm()).unwrap();
                let t = truth_of(&cfg);
                println!("    {p}: truth {:.3},{:.3}", t.0, t.1);
            }
        }
    }
}

/// Development aid (issue 25): one run of the procedure on a response cell as `tcpcal
/// simulate --cell` runs it (the camera reports its gamma), every frame it grabs detected
/// again through a pool of its own: the error against the truth, the 95 % radius, the edge
/// doubt and the pool's gain range. `DIAG_CELL=torch DIAG_SEED=1000 cargo test -p tcpcal-sim
/// --release --test response_cells diag_run -- --ignored --nocapture`.
#[test]
#[ignore = "a development aid: prints per frame"]
fn diag_run() {
    use tcpcal_procedure::{Action, Observation};
    let only = std::env::var("DIAG_CELL").unwrap_or_default();
    let seed: u64 = std::env::var("DIAG_SEED").map_or(0, |v| v.parse().unwrap());
    let (name, base) = response_cells()
        .into_iter()
        .find(|(n, _)| n.contains(&only))
        .expect("a cell");
    let cfg = tcpcal_sim::study::cell_config_on(&base, tcpcal_sim::StudyKind::Accuracy, seed);
    let pcfg = tcpcal_procedure::ProcedureConfig {
        camera_gamma: base.reported_gamma(),
        ..tcpcal_procedure::ProcedureConfig::default()
    };
    let mut pool = tcpcal_vision::ResponsePool::with_gamma(base.reported_gamma().unwrap()).unwrap();
    let mut twin = tcpcal_sim::Driver::new(cfg).unwrap();
    let mut p = tcpcal_procedure::Procedure::new(pcfg);
    println!("{name} seed {seed}");
    for _ in 0..2000 {
        let request = match p.poll() {
            Action::Request(r) => r.clone(),
            Action::Paused => {
                p.resume();
                continue;
            }
            Action::Done(_) => return println!("done"),
            Action::Failed(f) => return println!("failed: {f:?}"),
        };
        let obs = twin.execute(&request).unwrap();
        if let Observation::Frame { image, origin, .. } = &obs {
            let t = truth_in(twin.cell(), ball_radius_of(&base));
            let t = (t.0 - origin.0 as f64, t.1 - origin.1 as f64);
            if let Ok(d) = std::env::var("DIAG_PGM_DIR") {
                let p = format!("{d}/run_{}.pgm", pool.frames() + 1);
                std::fs::write(&p, image.to_pgm()).unwrap();
                println!("    {p}: truth {:.3},{:.3}", t.0, t.1);
            }
            match pool.detect(image) {
                Ok(m) => {
                    let d = m.detection;
                    println!(
                        "frame {}: err {:.3} r95 {:.3} edge_sd {:.3} {:?} gain range {:?}",
                        pool.frames(),
                        libm::hypot(d.u - t.0, d.v - t.1),
                        TIP_95_FACTOR * d.sigma_px,
                        m.response.edge_shift_sd_px,
                        m.response.response,
                        pool.response().and_then(|r| r.gain_range)
                    );
                }
                Err(e) => println!("frame: {e}"),
            }
        }
        let _ = p.handle(obs);
    }
}
