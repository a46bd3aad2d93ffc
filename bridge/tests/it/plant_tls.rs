//! Issue 30: replication over TLS when the URL asks for it (`sslmode=require`): the server's
//! certificate is verified against `sslrootcert`; one that is not trusted is refused with a
//! clear message, nothing is sent in clear instead, and calibrations go on.

use crate::common;
use crate::plant_support;

use std::time::Duration;

use common::{TOKEN, connect, send, wait_for};
use plant_support::{PASSWORD, Pg, spawn_bridge, url_file, wait_records};
use tcpcal_procedure::testing::calibration_result;
use tcpcal_protocol::{ClientMessage, KukaFrame, LinkState, ServerMessage, SessionEvent};

async fn calibrate_once(addr: std::net::SocketAddr) {
    let mut op = connect(addr, Some(TOKEN)).await;
    wait_for(
        &mut op,
        |m| matches!(m, ServerMessage::State { state } if state.link == LinkState::Connected),
    )
    .await;
    let result = calibration_result(KukaFrame::new(0.4, -1.0, 160.0, 0.0, 0.3, 0.0));
    send(
        &mut op,
        &ClientMessage::Publish {
            event: SessionEvent::Result(Box::new(result)),
        },
    )
    .await;
    wait_for(&mut op, |m| {
        matches!(
            m,
            ServerMessage::Event {
                event: SessionEvent::Result(_)
            }
        )
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn records_replicate_over_verified_tls_and_an_untrusted_server_is_refused() {
    let (pg, ca) = Pg::start_tls("tls").await;
    let dir = std::env::temp_dir().join(format!("tcpcal-plant-tls-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let ca_file = dir.join("plant-ca.pem");
    std::fs::write(&ca_file, &ca).unwrap();
    let url = format!(
        "{}?sslmode=require&sslrootcert={}",
        pg.url(PASSWORD),
        ca_file.display()
    );
    let bridge = spawn_bridge(
        &dir.join("a"),
        &url_file(&dir.join("ok"), &url),
        "cell-tls",
        &[],
    );
    calibrate_once(bridge.addr).await;
    let plant = pg.plant().await;
    assert_eq!(wait_records(&plant, "cell-tls", 1).await, 1);
    let admin = pg.admin().await;
    let encrypted: Vec<bool> = admin
        .query(
            "SELECT s.ssl FROM pg_stat_ssl s JOIN pg_stat_activity a USING (pid)
             WHERE a.application_name = 'tcpcal-bridge'",
            &[],
        )
        .await
        .unwrap()
        .into_iter()
        .map(|r| r.get(0))
        .collect();
    assert_eq!(encrypted, [true], "the bridge's session is encrypted");
    drop(bridge);

    // A CA that did not sign the server's certificate: refused, said, nothing sent.
    let other = rcgen::generate_simple_self_signed(vec!["127.0.0.1".into()]).unwrap();
    let wrong_ca = dir.join("other-ca.pem");
    std::fs::write(&wrong_ca, other.cert.pem()).unwrap();
    let url = format!(
        "{}?sslmode=require&sslrootcert={}",
        pg.url(PASSWORD),
        wrong_ca.display()
    );
    let bridge = spawn_bridge(
        &dir.join("b"),
        &url_file(&dir.join("bad"), &url),
        "cell-untrusted",
        &[],
    );
    calibrate_once(bridge.addr).await;
    assert!(
        bridge
            .log_has(
                "TLS to the plant database tcpcal@127.0.0.1",
                Duration::from_secs(60)
            )
            .await,
        "{}",
        bridge.output()
    );
    assert_eq!(wait_records(&plant, "cell-untrusted", 0).await, 0);
    assert!(!bridge.output().contains(PASSWORD));
    drop(bridge);
    let _ = std::fs::remove_dir_all(&dir);
}
