//! The run's authority and its certificates, and a real Zenoh router with mutual TLS in
//! this process: the run's hosts are admitted; another run's certificates, an expired one,
//! none, and a plain-TCP client are refused, each with its reason named.

use super::*;
use crate::bridge::{Auth, BridgeConfig, Side, client_config, head_config};
use sscnav_common::ipc::RunPrefix;
use zenoh::Wait;

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sscnav-tls-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn mode(p: &Path) -> u32 {
    std::fs::metadata(p).unwrap().permissions().mode() & 0o777
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A host certificate of the authority in `run_tls` that expired a day ago.
fn expired(run_tls: &Path, out: &Path) -> HostFiles {
    let issuer = load_issuer(run_tls).unwrap();
    private_dir(out).unwrap();
    let files = HostFiles::in_dir(out);
    std::fs::copy(run_tls.join(CA_FILE), &files.ca).unwrap();
    let now = time::OffsetDateTime::now_utc();
    let when = (
        now - time::Duration::days(30),
        now - time::Duration::days(1),
    );
    issue(&issuer, "old", &[], false, when, &files).unwrap();
    files
}

#[test]
fn a_run_authority_issues_private_certificates_and_checks_them() {
    let root = temp("issue");
    let run_tls = root.join("run/tls");
    let head = prepare_head(&run_tls, "r1", &["127.0.0.1".into()]).unwrap();
    let ca_first = std::fs::read_to_string(&head.ca).unwrap();
    assert_eq!(mode(&run_tls), 0o700);
    for f in [&head.ca, &head.cert, &head.key, &run_tls.join(CA_KEY_FILE)] {
        assert_eq!(mode(f), 0o600, "{}", f.display());
    }
    // A second start keeps the authority and issues the head a new certificate.
    let cert_first = std::fs::read_to_string(&head.cert).unwrap();
    prepare_head(&run_tls, "r1", &["127.0.0.1".into()]).unwrap();
    assert_eq!(std::fs::read_to_string(&head.ca).unwrap(), ca_first);
    assert_ne!(std::fs::read_to_string(&head.cert).unwrap(), cert_first);

    let host = issue_host(&run_tls, "actors-1", 30, &root.join("host")).unwrap();
    assert_eq!(mode(&root.join("host")), 0o700);
    for f in [&host.ca, &host.cert, &host.key] {
        assert_eq!(mode(f), 0o600, "{}", f.display());
    }
    assert!(
        !root.join("host").join(CA_KEY_FILE).exists(),
        "the authority's key stays"
    );
    host.check_client().unwrap();

    // Another run's certificate, an expired one, the head's (a server's), a broken key.
    let other = prepare_head(&root.join("other/tls"), "r2", &[]).unwrap();
    let foreign = issue_host(&root.join("other/tls"), "x", 30, &root.join("foreign")).unwrap();
    std::fs::copy(&host.ca, &foreign.ca).unwrap();
    let e = format!("{:#}", foreign.check_client().unwrap_err());
    assert!(e.contains("another run") && e.contains("cert.pem"), "{e}");
    let old = expired(&run_tls, &root.join("old"));
    let e = format!("{:#}", old.check_client().unwrap_err());
    assert!(e.contains("expired"), "{e}");
    let e = format!("{:#}", head.check_client().unwrap_err());
    assert!(e.contains("other end"), "{e}");
    std::fs::write(&host.key, "-----BEGIN PRIVATE KEY-----\nnot a key\n").unwrap();
    let e = format!("{:#}", host.check_client().unwrap_err());
    assert!(
        e.contains("key.pem") && e.contains("not a PEM private key"),
        "{e}"
    );
    assert!(sscnav_common::exit::is_config_error(
        &*host.check_client().unwrap_err()
    ));
    drop(other);

    // No authority, no host name.
    let e = format!(
        "{:#}",
        issue_host(&root.join("none"), "h", 30, &root.join("o")).unwrap_err()
    );
    assert!(
        e.contains("no run authority") && e.contains("--listen tls/"),
        "{e}"
    );
    let e = format!(
        "{:#}",
        issue_host(&run_tls, " ", 30, &root.join("o")).unwrap_err()
    );
    assert!(e.contains("--host"), "{e}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn head_names_skip_an_unspecified_address_and_keep_the_extra_names() {
    let n = head_names("tls/10.0.0.5:7447", &[]);
    assert_eq!(n[0], "10.0.0.5");
    assert!(n.contains(&"localhost".to_string()) && n.contains(&"127.0.0.1".to_string()));
    let n = head_names("tls/0.0.0.0:7447", &["head.lab".into()]);
    assert!(
        !n.contains(&"0.0.0.0".to_string()) && n[0] == "head.lab",
        "{n:?}"
    );
    assert_eq!(endpoint_host("tls/[::1]:7447"), Some("::1"));
}

fn bridge_config(side: Side, endpoint: &str, auth: Auth) -> BridgeConfig {
    BridgeConfig {
        side,
        run: "tlsrun".into(),
        prefix: RunPrefix::unique("tlstest"),
        endpoint: endpoint.into(),
        auth,
        compression: false,
        id: 0,
    }
}

/// A client configuration that gives up after 1 s instead of the bridge's 5 (a refused
/// client would otherwise wait out the whole connect timeout).
fn quick(c: anyhow::Result<zenoh::Config>) -> zenoh::Config {
    let mut c = c.unwrap();
    c.insert_json5("connect/timeout_ms", "1000").unwrap();
    c
}

#[test]
fn a_tls_head_admits_only_its_run_s_hosts_and_the_refusals_name_their_reason() {
    let root = temp("zenoh");
    let run_tls = root.join("run/tls");
    prepare_head(&run_tls, "tlsrun", &["127.0.0.1".into()]).unwrap();
    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let head = zenoh::open(
        head_config(&bridge_config(
            Side::Head,
            &endpoint,
            Auth::Certificates(run_tls.clone()),
        ))
        .unwrap(),
    )
    .wait()
    .unwrap();

    // This run's host: admitted, by Zenoh and by the handshake of our own.
    let host = issue_host(&run_tls, "actors-1", 30, &root.join("host")).unwrap();
    let client = zenoh::open(
        client_config(&bridge_config(
            Side::Actors,
            &endpoint,
            Auth::Certificates(root.join("host")),
        ))
        .unwrap(),
    )
    .wait()
    .expect("the run's own host is admitted");
    assert!(client.info().routers_zid().wait().next().is_some());
    assert_eq!(diagnose(&endpoint, &host), None);
    client.close().wait().unwrap();

    // Refused, each with its reason (and never a key in it).
    let other_tls = root.join("other/tls");
    prepare_head(&other_tls, "other", &[]).unwrap();
    let foreign = issue_host(&other_tls, "intruder", 30, &root.join("foreign")).unwrap();
    let mixed = issue_host(&other_tls, "intruder", 30, &root.join("mixed")).unwrap();
    std::fs::copy(&host.ca, &mixed.ca).unwrap();
    let old = expired(&run_tls, &root.join("old"));
    let key = std::fs::read_to_string(&host.key).unwrap();
    let cases = [
        (
            "another run's certificates",
            diagnose(&endpoint, &foreign),
            "this host refused the head's certificate: not of the run's authority",
        ),
        (
            "a certificate of another run",
            diagnose(&endpoint, &mixed),
            "the head refused this host's certificate: not of the run's authority",
        ),
        (
            "an expired certificate",
            diagnose(&endpoint, &old),
            "the head refused this host's certificate: expired",
        ),
        (
            "no certificate",
            diagnose_as(&endpoint, &host, false),
            "the head refused this host's certificate",
        ),
    ];
    for (case, d, says) in cases {
        let d = d.unwrap_or_else(|| panic!("{case}: admitted"));
        assert!(d.reason.contains(says), "{case}: {}", d.reason);
        assert!(d.certificate_refused, "{case}");
        assert!(!d.reason.contains(key.trim()), "{case}");
    }
    // Zenoh itself refuses them too.
    let zopen = |dir: &Path| {
        zenoh::open(quick(client_config(&bridge_config(
            Side::Actors,
            &endpoint,
            Auth::Certificates(dir.to_path_buf()),
        ))))
        .wait()
    };
    assert!(zopen(&root.join("foreign")).is_err(), "another run's host");
    assert!(zopen(&root.join("mixed")).is_err(), "a foreign certificate");

    // A plain-TCP client against the TLS head: refused.
    let cred = root.join("credentials");
    crate::bridge::credentials::make_if_missing(&cred, "tlsrun").unwrap();
    let plain = zenoh::open(quick(client_config(&bridge_config(
        Side::Actors,
        &format!("tcp/127.0.0.1:{port}"),
        Auth::Password(cred.clone()),
    ))))
    .wait();
    assert!(plain.is_err(), "a tcp/ client joined a tls/ head");

    // A TLS client against a plain-TCP head: named as such.
    let tcp_port = free_port();
    let tcp_head = zenoh::open(
        head_config(&bridge_config(
            Side::Head,
            &format!("tcp/127.0.0.1:{tcp_port}"),
            Auth::Password(cred),
        ))
        .unwrap(),
    )
    .wait()
    .unwrap();
    let d = diagnose(&format!("tls/127.0.0.1:{tcp_port}"), &host).expect("refused");
    assert!(!d.certificate_refused, "{}", d.reason);
    assert!(
        d.reason.contains("the TLS handshake failed"),
        "{}",
        d.reason
    );
    tcp_head.close().wait().unwrap();
    head.close().wait().unwrap();
    // Nothing listens any more: the reason is the connection.
    let d = diagnose(&endpoint, &host).expect("nothing listens");
    assert!(d.reason.contains("connecting to"), "{}", d.reason);
    std::fs::remove_dir_all(&root).unwrap();
}
