//! The small workflows of the page as enums, one state each instead of a set of `Option`s
//! and flags that could disagree: how the page was opened, where it stands in a hand-over
//! of control, and what a mouse drag moves.

/// What the page's address carried (`#token=` for the operator link, `#observer=` for an
/// observer link); the operator link wins when both are there, as the bridge's hello has it.
#[derive(Debug, Clone, PartialEq)]
pub enum PageLink {
    /// The operator link's token.
    Operator(String),
    /// An observer link's token.
    Observer(String),
    /// Neither: the page watches as an anonymous observer (where the bridge allows it).
    Anonymous,
}

impl PageLink {
    /// From the tokens read from the address.
    pub fn new(operator: Option<String>, observer: Option<String>) -> Self {
        match (operator, observer) {
            (Some(t), _) => PageLink::Operator(t),
            (None, Some(t)) => PageLink::Observer(t),
            (None, None) => PageLink::Anonymous,
        }
    }

    /// The token the hello carries, if any.
    pub fn token(&self) -> Option<String> {
        match self {
            PageLink::Operator(t) | PageLink::Observer(t) => Some(t.clone()),
            PageLink::Anonymous => None,
        }
    }

    /// True for the operator link (the page may take or request control).
    pub fn is_operator(&self) -> bool {
        matches!(self, PageLink::Operator(_))
    }
}

/// Where this page stands in a hand-over of control.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Handover {
    /// Nothing asked or given.
    #[default]
    Idle,
    /// This read-only page asked for control with this ticket; the next hello shows it
    /// once the operator hands over.
    Requested(String),
    /// This operator page handed control over: its connection closes by design.
    HandedOver,
}

impl Handover {
    /// The ticket of this page's request for control, for the hello.
    pub fn ticket(&self) -> Option<String> {
        match self {
            Handover::Requested(t) => Some(t.clone()),
            Handover::Idle | Handover::HandedOver => None,
        }
    }

    /// Forgets a request for control (granted or refused); a hand-over stays.
    pub fn request_ended(&mut self) {
        if let Handover::Requested(_) = self {
            *self = Handover::Idle;
        }
    }
}

/// What a mouse drag moves, from where it last was (client px).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Drag {
    /// No button held.
    #[default]
    None,
    /// Pans the live view.
    Live { x: f64, y: f64 },
    /// Orbits the 3D preview.
    Preview { x: f64, y: f64 },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_operator_link_wins_and_only_a_request_has_a_ticket() {
        let both = PageLink::new(Some("op".into()), Some("obs".into()));
        assert_eq!(both.token().as_deref(), Some("op"));
        assert!(both.is_operator());
        let watch = PageLink::new(None, Some("obs".into()));
        assert_eq!(watch.token().as_deref(), Some("obs"));
        assert!(!watch.is_operator());
        assert_eq!(PageLink::new(None, None).token(), None);
        let mut h = Handover::Requested("t".into());
        assert_eq!(h.ticket().as_deref(), Some("t"));
        h.request_ended();
        assert_eq!(h, Handover::Idle);
        let mut h = Handover::HandedOver;
        h.request_ended();
        assert_eq!((h.ticket(), h), (None, Handover::HandedOver));
    }
}
