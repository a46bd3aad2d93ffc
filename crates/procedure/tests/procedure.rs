//! The procedure's input checks, with no twin: stale or mismatched observations are
//! rejected and leave the state untouched. (The calibrations against the twin live in
//! `tcpcal-sim`'s tests, which drive this crate; the scripted ones in `scripted.rs`.)
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tcpcal_procedure::{Action, InputError, Observation, Procedure, ProcedureConfig};

#[test]
fn stale_or_wrong_observations_are_rejected() {
    let mut p = Procedure::new(ProcedureConfig::default());
    let id = match p.poll() {
        Action::Request(r) => r.id(),
        other => panic!("{other:?}"),
    };
    let before = p.clone();
    assert!(matches!(
        p.handle(Observation::ReplyLost { id: id + 5 }),
        Err(InputError::UnexpectedId { .. })
    ));
    assert!(matches!(
        p.handle(Observation::FrameLost { id }),
        Err(InputError::WrongKind { .. })
    ));
    assert_eq!(p, before);
}
