//! Timing of the KRL value parser on the reply the bridge reads most (`$POS_ACT`, an E6POS
//! of 14 numbers), against a reference measured in the same run: serde_json parsing the
//! same pose written as JSON into a struct (a mature, optimised parser of comparable text).
//! Prints the criterion figures, then the ratio KRL / JSON.
//!
//! Run: `cargo bench -p tcpcal-kuka --bench krl_parse`.
#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::time::Duration;

use criterion::Criterion;
use serde::Deserialize;
use tcpcal_kuka::krl::KrlValue;

/// `$POS_ACT` as the twin (and a KR C4) reports it.
const KRL: &str = "{E6POS: X 620.0, Y 0.0, Z 995.0, A 0.0, B 90.0, C 0.0, S 6, T 2, E1 0.0, E2 0.0, E3 0.0, E4 0.0, E5 0.0, E6 0.0}";
/// The same pose as JSON, for the reference parser.
const JSON: &str = r#"{"x":620.0,"y":0.0,"z":995.0,"a":0.0,"b":90.0,"c":0.0,"s":6,"t":2,"e1":0.0,"e2":0.0,"e3":0.0,"e4":0.0,"e5":0.0,"e6":0.0}"#;
/// Parses per timing round of the ratio.
const RATIO_ITERATIONS: u32 = 20_000;
/// Rounds of the ratio; the fastest of each parser counts (least disturbed by the machine).
const RATIO_ROUNDS: usize = 15;

/// The reference's target type: the fields of an E6POS.
#[derive(Deserialize)]
#[allow(dead_code)]
struct E6PosJson {
    x: f64,
    y: f64,
    z: f64,
    a: f64,
    b: f64,
    c: f64,
    s: i32,
    t: i32,
    e1: f64,
    e2: f64,
    e3: f64,
    e4: f64,
    e5: f64,
    e6: f64,
}

fn krl() -> KrlValue {
    KrlValue::parse(black_box(KRL)).unwrap()
}

fn json() -> E6PosJson {
    serde_json::from_str(black_box(JSON)).unwrap()
}

/// Fastest time per call of `f` over the rounds.
// A benchmark times itself natively: the pure-crate clock ban is for library code.
#[allow(clippy::disallowed_methods)]
fn fastest<T>(f: fn() -> T) -> Duration {
    (0..RATIO_ROUNDS)
        .map(|_| {
            let t = std::time::Instant::now();
            for _ in 0..RATIO_ITERATIONS {
                black_box(f());
            }
            t.elapsed() / RATIO_ITERATIONS
        })
        .min()
        .unwrap_or_default()
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    c.bench_function("krl_parse_e6pos", |b| b.iter(krl));
    c.bench_function("reference_serde_json_e6pos", |b| b.iter(json));
    c.final_summary();
    // Interleaved so a change of machine load hits both.
    let (mut k, mut j) = (Duration::MAX, Duration::MAX);
    for _ in 0..3 {
        k = k.min(fastest(krl));
        j = j.min(fastest(json));
    }
    println!(
        "krl parse E6POS {:.0} ns, serde_json of the same pose {:.0} ns: ratio KRL/JSON {:.2}",
        k.as_secs_f64() * 1e9,
        j.as_secs_f64() * 1e9,
        k.as_secs_f64() / j.as_secs_f64()
    );
}
