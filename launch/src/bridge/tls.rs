//! TLS for the bridge (`tls/HOST:PORT` endpoints): every run has a certificate authority of
//! its own, made by its first `launch train --listen tls/…` in `<run dir>/tls/`, which
//! issues the head its server certificate (at every start, for the names it listens on) and
//! each actor host a client certificate (`launch certs`). The head's Zenoh router requires a
//! client certificate of this authority (mutual TLS, TLS 1.3, rustls through Zenoh's
//! `transport_tls`); an actor host's bridge accepts only a head certificate of it. A
//! certificate of another run's authority, an expired one, or none is refused during the
//! handshake, before any message flows.
//!
//! Every directory of certificates holds [`CA_FILE`] (the run's authority), [`CERT_FILE`]
//! and [`KEY_FILE`] (this host's certificate and private key); the head's also holds
//! [`CA_KEY_FILE`], the authority's key, which never leaves the head. Files are written
//! atomically with mode 0600 in a 0700 directory. Keys are ECDSA P-256.
//!
//! Revocation lists are not supported (Zenoh's TLS link takes none): a host whose
//! certificate must no longer be accepted needs a new run authority (a new run directory).

use std::io::{Read, Write};
use std::net::TcpStream;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use rcgen::{
    BasicConstraints, CertificateParams, DistinguishedName, DnType, ExtendedKeyUsagePurpose, IsCa,
    Issuer, KeyPair, KeyUsagePurpose,
};
use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer, ServerName, UnixTime};
use sscnav_common::exit::ConfigError;

/// The run's authority's certificate (in every directory of certificates).
pub const CA_FILE: &str = "ca.pem";
/// The authority's private key (only in the head's `<run dir>/tls/`).
pub const CA_KEY_FILE: &str = "ca-key.pem";
/// This host's certificate.
pub const CERT_FILE: &str = "cert.pem";
/// This host's private key.
pub const KEY_FILE: &str = "key.pem";

/// Days an authority is valid from its making.
const CA_DAYS: i64 = 3650;
/// Days the head's certificate is valid (it is issued anew at every start of the head).
const HEAD_DAYS: i64 = 365;

/// The files of one host's side of a TLS link.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostFiles {
    /// The run's authority's certificate.
    pub ca: PathBuf,
    /// This host's certificate.
    pub cert: PathBuf,
    /// This host's private key.
    pub key: PathBuf,
}

impl HostFiles {
    /// The files of the directory `dir`.
    pub fn in_dir(dir: &Path) -> HostFiles {
        HostFiles {
            ca: dir.join(CA_FILE),
            cert: dir.join(CERT_FILE),
            key: dir.join(KEY_FILE),
        }
    }

    /// Read and check an actor host's files before it connects: each parses, and the
    /// certificate is a client certificate of the authority in `ca.pem`, valid now. A
    /// problem is a [`ConfigError`] naming the file and the reason (never a key's bytes).
    pub fn check_client(&self) -> anyhow::Result<()> {
        let ca = read_certs(&self.ca)?;
        let cert = read_certs(&self.cert)?;
        read_key(&self.key)?;
        let roots = root_store(&ca, &self.ca)?;
        let verifier = rustls::server::WebPkiClientVerifier::builder_with_provider(
            Arc::new(roots),
            ring_provider(),
        )
        .build()
        .map_err(|e| ConfigError(format!("{}: {e}", self.ca.display())))?;
        verifier
            .verify_client_cert(&cert[0], &cert[1..], UnixTime::now())
            .map_err(|e| {
                ConfigError(format!(
                    "{}: not a valid actor-host certificate of the authority in {}: {}",
                    self.cert.display(),
                    self.ca.display(),
                    reason(&e.to_string())
                ))
            })?;
        Ok(())
    }
}

/// rustls's ring provider, the one Zenoh's TLS link installs (rustls deprecates it for
/// lacking post-quantum key exchange, which only its aws-lc-rs provider has: building that
/// C library would cost every fresh build minutes).
#[allow(deprecated)]
fn ring_provider() -> Arc<rustls::crypto::CryptoProvider> {
    Arc::new(rustls::crypto::ring::default_provider())
}

/// Whether `endpoint` is a TLS endpoint (`tls/HOST:PORT`).
pub fn is_tls(endpoint: &str) -> bool {
    endpoint.starts_with("tls/")
}

/// `HOST` of `tls/HOST:PORT` (brackets of an IPv6 address removed).
pub fn endpoint_host(endpoint: &str) -> Option<&str> {
    let addr = endpoint.split_once('/')?.1;
    let (host, _) = addr.rsplit_once(':')?;
    Some(host.trim_start_matches('[').trim_end_matches(']'))
}

/// The names the head's certificate carries for `--listen ENDPOINT`: its host (unless it is
/// an unspecified address such as 0.0.0.0), this machine's host name, `localhost`,
/// `127.0.0.1`, and `extra` (what actor hosts connect to when the head listens on every
/// address).
pub fn head_names(endpoint: &str, extra: &[String]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    let mut add = |n: &str| {
        let n = n.trim();
        if !n.is_empty() && !names.iter().any(|m| m == n) {
            names.push(n.to_string());
        }
    };
    if let Some(h) = endpoint_host(endpoint)
        && !h
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_unspecified())
    {
        add(h);
    }
    for e in extra {
        add(e);
    }
    // This machine's name, where it is one a certificate can carry.
    if let Ok(h) = std::fs::read_to_string("/proc/sys/kernel/hostname")
        && h.trim()
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '.')
    {
        add(&h);
    }
    add("localhost");
    add("127.0.0.1");
    names
}

/// Make the run's authority in `dir` if it has none (`ca.pem`, `ca-key.pem`; kept when the
/// run resumes) and issue the head's certificate for `names` (anew at every start: the
/// address it listens on may change). Returns the head's files.
pub fn prepare_head(dir: &Path, run: &str, names: &[String]) -> anyhow::Result<HostFiles> {
    private_dir(dir)?;
    let (ca_cert, ca_key) = (dir.join(CA_FILE), dir.join(CA_KEY_FILE));
    if !ca_key.exists() {
        let key = KeyPair::generate().context("making the run's authority key")?;
        let mut p = CertificateParams::new(Vec::<String>::new())?;
        p.distinguished_name = name(&format!("sscnav run {run} authority {}", random_tag()?));
        p.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
        (p.not_before, p.not_after) = validity(CA_DAYS);
        let cert = p.self_signed(&key).context("making the run's authority")?;
        write_private(&ca_key, &key.serialize_pem())?;
        write_private(&ca_cert, &cert.pem())?;
    }
    let issuer = load_issuer(dir)?;
    let files = HostFiles::in_dir(dir);
    issue(&issuer, "head", names, true, validity(HEAD_DAYS), &files)?;
    Ok(files)
}

/// Issue actor host `host` a client certificate of the run authority in `run_tls` (the
/// head's `<run dir>/tls/`), valid for `days`, into `out` (`ca.pem`, `cert.pem`, `key.pem`).
pub fn issue_host(run_tls: &Path, host: &str, days: i64, out: &Path) -> anyhow::Result<HostFiles> {
    if host.trim().is_empty() || host.chars().any(char::is_control) {
        return Err(ConfigError(format!("--host {host:?}: expected a host name")).into());
    }
    if days < 1 {
        return Err(ConfigError(format!("--days {days}: expected ≥ 1")).into());
    }
    let issuer = load_issuer(run_tls)?;
    private_dir(out)?;
    let files = HostFiles::in_dir(out);
    std::fs::copy(run_tls.join(CA_FILE), &files.ca)
        .with_context(|| format!("copying the authority into {}", files.ca.display()))?;
    std::fs::set_permissions(&files.ca, std::fs::Permissions::from_mode(0o600))?;
    issue(&issuer, host, &[], false, validity(days), &files)?;
    Ok(files)
}

/// The authority of `dir` as an issuer (its certificate and key).
fn load_issuer(dir: &Path) -> anyhow::Result<Issuer<'static, KeyPair>> {
    let (ca_cert, ca_key) = (dir.join(CA_FILE), dir.join(CA_KEY_FILE));
    if !ca_key.is_file() || !ca_cert.is_file() {
        return Err(ConfigError(format!(
            "{}: no run authority ({} and {}): it is made by the run's `launch train … --listen tls/HOST:PORT`",
            dir.display(),
            CA_FILE,
            CA_KEY_FILE
        ))
        .into());
    }
    let read =
        |p: &Path| std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()));
    let key = KeyPair::from_pem(&read(&ca_key)?)
        .map_err(|e| ConfigError(format!("{}: not a private key: {e}", ca_key.display())))?;
    Issuer::from_ca_cert_pem(&read(&ca_cert)?, key)
        .map_err(|e| ConfigError(format!("{}: not a certificate: {e}", ca_cert.display())).into())
}

/// Sign a certificate for `cn` (with `names` as subject alternative names), a server's
/// (the head) or a client's (an actor host), and write it and its key into `files`.
fn issue(
    issuer: &Issuer<'static, KeyPair>,
    cn: &str,
    names: &[String],
    server: bool,
    (not_before, not_after): (time::OffsetDateTime, time::OffsetDateTime),
    files: &HostFiles,
) -> anyhow::Result<()> {
    let key = KeyPair::generate().context("making a host key")?;
    let mut p = CertificateParams::new(names.to_vec())
        .with_context(|| format!("certificate names {names:?}"))?;
    p.distinguished_name = name(cn);
    p.is_ca = IsCa::ExplicitNoCa;
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    p.extended_key_usages = vec![if server {
        ExtendedKeyUsagePurpose::ServerAuth
    } else {
        ExtendedKeyUsagePurpose::ClientAuth
    }];
    p.use_authority_key_identifier_extension = true;
    (p.not_before, p.not_after) = (not_before, not_after);
    let cert = p
        .signed_by(&key, issuer)
        .context("signing a host certificate")?;
    write_private(&files.key, &key.serialize_pem())?;
    write_private(&files.cert, &cert.pem())?;
    Ok(())
}

fn name(cn: &str) -> DistinguishedName {
    let mut d = DistinguishedName::new();
    d.push(DnType::CommonName, cn);
    d
}

/// From an hour ago (clocks of hosts differ a little) to `days` from now.
fn validity(days: i64) -> (time::OffsetDateTime, time::OffsetDateTime) {
    let now = time::OffsetDateTime::now_utc();
    (
        now - time::Duration::hours(1),
        now + time::Duration::days(days),
    )
}

fn random_tag() -> anyhow::Result<String> {
    let mut b = [0u8; 6];
    std::fs::File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut b))
        .context("reading /dev/urandom")?;
    Ok(b.iter().map(|x| format!("{x:02x}")).collect())
}

/// `dir` created if missing, mode 0700.
fn private_dir(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
        .with_context(|| format!("making {} private", dir.display()))
}

/// Write `text` to `path` atomically, mode 0600 from its creation.
fn write_private(path: &Path, text: &str) -> anyhow::Result<()> {
    let tmp = path.with_extension("tmp");
    let _ = std::fs::remove_file(&tmp);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(&tmp)
        .with_context(|| format!("creating {}", tmp.display()))?;
    f.write_all(text.as_bytes())
        .and_then(|()| f.sync_all())
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))
}

fn read_bytes(path: &Path) -> anyhow::Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| ConfigError(format!("reading {}: {e}", path.display())).into())
}

fn read_certs(path: &Path) -> anyhow::Result<Vec<CertificateDer<'static>>> {
    let bytes = read_bytes(path)?;
    let certs: Vec<CertificateDer<'static>> = CertificateDer::pem_slice_iter(&bytes)
        .collect::<Result<_, _>>()
        .map_err(|e| ConfigError(format!("{}: not PEM certificates: {e}", path.display())))?;
    if certs.is_empty() {
        return Err(ConfigError(format!("{}: no certificate in it", path.display())).into());
    }
    Ok(certs)
}

fn read_key(path: &Path) -> anyhow::Result<PrivateKeyDer<'static>> {
    let bytes = read_bytes(path)?;
    PrivateKeyDer::from_pem_slice(&bytes).map_err(|e| {
        // Never the key's bytes: only what is wrong with the file.
        ConfigError(format!("{}: not a PEM private key ({e})", path.display())).into()
    })
}

fn root_store(
    ca: &[CertificateDer<'static>],
    path: &Path,
) -> anyhow::Result<rustls::RootCertStore> {
    let mut roots = rustls::RootCertStore::empty();
    for c in ca {
        roots.add(c.clone()).map_err(|e| {
            ConfigError(format!(
                "{}: not a certificate authority: {e}",
                path.display()
            ))
        })?;
    }
    Ok(roots)
}

/// A rustls error in words a user acts on (what is wrong with a certificate, or with the
/// peer), followed by rustls's own words.
fn reason(e: &str) -> String {
    let has = |keys: &[&str]| keys.iter().any(|k| e.contains(k));
    let why = if has(&["UnknownIssuer", "UnknownCA"]) {
        "not of the run's authority (a certificate of another run?)"
    } else if has(&["Expired", "expired"]) {
        "expired (issue a new one with `launch certs`)"
    } else if has(&["NotValidYet", "not valid yet"]) {
        "not valid yet (is this host's clock right?)"
    } else if has(&["CertificateRequired"]) {
        "none was presented"
    } else if has(&["NotValidForName", "not valid for name"]) {
        "it does not carry the name connected to (the head's `launch train --tls-name NAME`)"
    } else if has(&[
        "InvalidPurpose",
        "UnsupportedCertificate",
        "extended key usage",
    ]) {
        "a certificate for the other end of the link"
    } else if has(&["DecryptError", "BadSignature"]) {
        "its signature does not verify"
    } else if has(&[
        "InvalidContentType",
        "CorruptMessage",
        "peer is incompatible",
    ]) {
        "the peer does not speak TLS there (a tcp/ head?)"
    } else if has(&[
        "unexpected end of file",
        "UnexpectedEof",
        "reset by peer",
        "close_notify",
    ]) {
        "the peer closed the connection during the TLS handshake (a tcp/ head?)"
    } else {
        return e.to_string();
    };
    format!("{why} [{e}]")
}

/// Why a TLS connection to the head failed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Diagnosis {
    /// What happened, in words, with rustls's own.
    pub reason: String,
    /// A certificate was refused (by either end): every retry would be refused again.
    pub certificate_refused: bool,
}

/// Why a TLS connection from these files to the head at `endpoint` fails, found with one handshake of our own (Zenoh only logs it): `None` when
/// the handshake is accepted. Used after Zenoh could not connect, to name the reason; never
/// prints a key.
pub fn diagnose(endpoint: &str, files: &HostFiles) -> Option<Diagnosis> {
    diagnose_as(endpoint, files, true)
}

/// [`diagnose`], presenting this host's certificate or (`present: false`) none.
fn diagnose_as(endpoint: &str, files: &HostFiles, present: bool) -> Option<Diagnosis> {
    match handshake(endpoint, files, present) {
        Ok(()) => None,
        Err((reason, certificate_refused)) => Some(Diagnosis {
            reason,
            certificate_refused,
        }),
    }
}

/// One TLS handshake with the head: `Err((why, a certificate was refused))`.
fn handshake(endpoint: &str, files: &HostFiles, present: bool) -> Result<(), (String, bool)> {
    let plain = |e: String| (e, false);
    let (Some(host), Some((_, addr))) = (endpoint_host(endpoint), endpoint.split_once('/')) else {
        return Err(plain(format!("{endpoint:?} is not TRANSPORT/HOST:PORT")));
    };
    let roots = read_certs(&files.ca)
        .and_then(|ca| root_store(&ca, &files.ca))
        .map_err(|e| plain(format!("{e:#}")))?;
    let builder = rustls::ClientConfig::builder_with_provider(ring_provider())
        .with_protocol_versions(&[&rustls::version::TLS13])
        .map_err(|e| plain(e.to_string()))?
        .with_root_certificates(roots);
    let config = if present {
        let certs = read_certs(&files.cert).map_err(|e| plain(format!("{e:#}")))?;
        let key = read_key(&files.key).map_err(|e| plain(format!("{e:#}")))?;
        builder
            .with_client_auth_cert(certs, key)
            .map_err(|e| plain(format!("this host's certificate and key: {e}")))?
    } else {
        builder.with_no_client_auth()
    };
    let server =
        ServerName::try_from(host.to_string()).map_err(|e| plain(format!("host {host:?}: {e}")))?;
    let mut conn = rustls::ClientConnection::new(Arc::new(config), server)
        .map_err(|e| plain(e.to_string()))?;
    let mut sock =
        TcpStream::connect(addr).map_err(|e| plain(format!("connecting to {addr}: {e}")))?;
    let _ = sock.set_read_timeout(Some(Duration::from_secs(2)));
    let _ = sock.set_write_timeout(Some(Duration::from_secs(2)));
    let mut tls = rustls::Stream::new(&mut conn, &mut sock);
    // TLS 1.3 tells a client that its certificate was refused only after the handshake: a
    // read shows the head's alert (a timeout: the head accepted and waits for Zenoh's first
    // message).
    let mut byte = [0u8; 1];
    let outcome = tls.flush().and_then(|()| tls.read(&mut byte));
    let e = match outcome {
        Ok(0) => "the head closed the connection after the TLS handshake".to_string(),
        Ok(_) => return Ok(()),
        Err(e)
            if matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            ) =>
        {
            if !conn.is_handshaking() {
                return Ok(());
            }
            "no TLS answer within 2 s: the peer does not speak TLS there (a tcp/ head?)".to_string()
        }
        Err(e) => e.to_string(),
    };
    let (who, refused) = if e.contains("received fatal alert") {
        ("the head refused this host's certificate", true)
    } else if e.contains("invalid peer certificate") {
        ("this host refused the head's certificate", true)
    } else {
        ("the TLS handshake failed", false)
    };
    Err((format!("{who}: {}", reason(&e)), refused))
}

#[cfg(test)]
mod tests;
