//! What the developer probes share: the twin of one accuracy-study run of a cell, from
//! `PROBE CELL.json [SEED]` on the command line.
use tcpcal_sim::{CellDesc, Driver, StudyKind};

/// The twin of the accuracy-study run SEED (default the cell's seed) of the cell in the
/// file named first on the command line; `usage` is said when it is missing.
pub fn study_driver(usage: &str) -> Result<Driver, String> {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).ok_or(usage)?;
    let text = std::fs::read_to_string(path).map_err(|e| e.to_string())?;
    let desc = CellDesc::from_json(&text).map_err(|e| e.to_string())?;
    let base = desc.to_config().map_err(|e| e.to_string())?;
    let seed: u64 = args
        .get(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(base.seed);
    let cfg = tcpcal_sim::study::cell_config_on(&base, StudyKind::Accuracy, seed);
    Driver::new(cfg).map_err(|e| e.to_string())
}
