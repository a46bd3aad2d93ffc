//! The connection to the bridge as plain state: what the page shows and what it
//! sends, independent of the browser so it is tested natively and in wasm.

use tcpcal_protocol::{ClientMessage, PROTOCOL_VERSION, Role, ServerMessage};

/// Where the page stands with the bridge.
#[derive(Debug, Clone, PartialEq)]
pub enum ConnectionState {
    /// Socket opening or hello sent, no answer yet.
    Connecting,
    /// Hello answered: the bridge's version and our role.
    Connected {
        /// Version of the bridge binary.
        bridge_version: String,
        /// Role the bridge granted us.
        role: Role,
        /// Robot the bridge drives.
        robot: String,
        /// Camera source the bridge streams.
        camera: String,
    },
    /// The bridge refused us or spoke nonsense; the text says why.
    Refused(String),
    /// No connection; the page retries by itself.
    Lost(String),
}

impl ConnectionState {
    /// One word for the status badge (also a CSS class).
    pub fn label(&self) -> &'static str {
        match self {
            ConnectionState::Connecting => "connecting",
            ConnectionState::Connected { .. } => "connected",
            ConnectionState::Refused(_) => "refused",
            ConnectionState::Lost(_) => "bridge lost",
        }
    }

    /// A sentence for the operator under the badge.
    pub fn detail(&self) -> String {
        match self {
            ConnectionState::Connecting => "Connecting to the bridge...".to_string(),
            ConnectionState::Connected {
                bridge_version,
                role,
                robot,
                camera,
            } => {
                let role = match role {
                    Role::Operator => "operator",
                    Role::Observer => "observer (read-only)",
                };
                format!(
                    "tcpcal-bridge {bridge_version} · {role} · robot: {robot} · camera: {camera}"
                )
            }
            ConnectionState::Refused(why) => format!("The bridge refused the connection: {why}"),
            ConnectionState::Lost(why) => {
                format!(
                    "Bridge lost: check that tcpcal-bridge is running; the page reconnects by itself ({why})."
                )
            }
        }
    }
}

/// The hello the page sends first on every (re)connection.
pub fn hello(token: Option<String>, ticket: Option<String>) -> String {
    ClientMessage::Hello {
        protocol_version: PROTOCOL_VERSION,
        token,
        client: "tcpcal-web".to_string(),
        ticket,
    }
    .encode()
}

/// The new state after a text message from the bridge.
pub fn on_text(state: &ConnectionState, text: &str) -> ConnectionState {
    match ServerMessage::decode(text) {
        Ok(ServerMessage::Hello {
            protocol_version, ..
        }) if protocol_version != PROTOCOL_VERSION => ConnectionState::Refused(format!(
            "bridge speaks protocol {protocol_version}, this page {PROTOCOL_VERSION}: reload the page or update the bridge"
        )),
        Ok(ServerMessage::Hello {
            bridge_version,
            role,
            robot,
            camera,
            ..
        }) => ConnectionState::Connected {
            bridge_version,
            role,
            robot,
            camera,
        },
        Ok(ServerMessage::Error { message, .. })
            if !matches!(state, ConnectionState::Connected { .. }) =>
        {
            ConnectionState::Refused(message)
        }
        Ok(_) => state.clone(),
        Err(e) => ConnectionState::Refused(format!("unreadable message from the bridge: {e}")),
    }
}

/// The token in a location hash like `#token=abc` (the operator's link), if any.
pub fn token_from_hash(hash: &str) -> Option<String> {
    hash.trim_start_matches('#')
        .split('&')
        .find_map(|kv| kv.strip_prefix("token="))
        .filter(|t| !t.is_empty())
        .map(str::to_string)
}

/// The observer link's token in a location hash like `#observer=abc`, if any.
pub fn observer_token_from_hash(hash: &str) -> Option<String> {
    hash.trim_start_matches('#')
        .split('&')
        .find_map(|kv| kv.strip_prefix("observer="))
        .filter(|t| !t.is_empty())
        .map(str::to_string)
}

/// The link a supporter watches with: this page's address with `#observer=TOKEN`.
pub fn observer_link(origin: &str, path: &str, token: &str) -> String {
    format!("{origin}{path}#observer={token}")
}

/// Whether the page asks for demo mode (`?demo` or `#demo`): the twin runs in the page.
pub fn demo_requested(search: &str, hash: &str) -> bool {
    let has = |s: &str| {
        s.trim_start_matches(['?', '#'])
            .split('&')
            .any(|kv| kv == "demo" || kv.starts_with("demo="))
    };
    has(search) || has(hash)
}

/// The WebSocket URL of the bridge that served a page at `protocol` + `host`.
pub fn ws_url(protocol: &str, host: &str) -> String {
    let scheme = if protocol == "https:" { "wss" } else { "ws" };
    format!("{scheme}://{host}{}", tcpcal_protocol::WS_PATH)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hello_answer_connects() {
        let reply = ServerMessage::Hello {
            protocol_version: PROTOCOL_VERSION,
            bridge_version: "9.9.9".into(),
            role: Role::Operator,
            robot: "digital twin".into(),
            camera: "sim".into(),
            robot_model: None,
        }
        .encode();
        let s = on_text(&ConnectionState::Connecting, &reply);
        assert_eq!(s.label(), "connected");
        assert!(s.detail().contains("9.9.9") && s.detail().contains("operator"));
    }

    #[test]
    fn version_mismatch_and_garbage_refuse() {
        let reply = ServerMessage::Hello {
            protocol_version: PROTOCOL_VERSION + 1,
            bridge_version: "x".into(),
            role: Role::Observer,
            robot: String::new(),
            camera: String::new(),
            robot_model: None,
        }
        .encode();
        assert_eq!(
            on_text(&ConnectionState::Connecting, &reply).label(),
            "refused"
        );
        assert_eq!(
            on_text(&ConnectionState::Connecting, "{nope").label(),
            "refused"
        );
    }

    #[test]
    fn token_and_url() {
        assert_eq!(token_from_hash("#token=abc"), Some("abc".into()));
        assert_eq!(token_from_hash("#x=1&token=q"), Some("q".into()));
        assert_eq!(token_from_hash("#token="), None);
        assert_eq!(observer_token_from_hash("#observer=o1"), Some("o1".into()));
        assert_eq!(
            token_from_hash("#observer=o1"),
            None,
            "never the operator's"
        );
        assert_eq!(
            observer_link("https://cell:8080", "/", "o1"),
            "https://cell:8080/#observer=o1"
        );
        assert_eq!(token_from_hash(""), None);
        assert_eq!(ws_url("http:", "127.0.0.1:8080"), "ws://127.0.0.1:8080/ws");
        assert_eq!(ws_url("https:", "h"), "wss://h/ws");
        assert!(hello(Some("t".into()), None).contains(r#""token":"t""#));
        assert!(demo_requested("?demo", ""));
        assert!(demo_requested("", "#token=x&demo"));
        assert!(!demo_requested("?x=1", "#token=demo"));
    }
}
