//! What `tcpcal simulate` tells the detector of a cell's camera response (issue 25), shared
//! by the single-cell run and the matrix.

use clap::ValueEnum;
use tcpcal_procedure::ProcedureConfig;

/// What the detector is told of a cell's camera response.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ResponseMode {
    /// The camera reports its gamma (GigE `GammaEnable`/`Gamma`); the gain is estimated.
    Reported,
    /// The whole response is told (`--camera-response`).
    Told,
    /// Nothing is told: the response is estimated from the images.
    Estimated,
}

impl ResponseMode {
    /// Sets what the procedure is told of `cell`'s camera.
    pub fn apply(self, procedure: &mut ProcedureConfig, cell: &tcpcal_sim::CellConfig) {
        match self {
            ResponseMode::Reported => procedure.camera_gamma = cell.reported_gamma(),
            ResponseMode::Told => procedure.camera_response = Some(cell.told_response()),
            ResponseMode::Estimated => {}
        }
    }
}
