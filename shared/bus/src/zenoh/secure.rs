//! The remote door (docs/remote.md): TLS, user/password authentication and
//! per-role access control of a Zenoh session, all expressed as zenoh's own
//! configuration (`transport/link/tls`, `transport/auth/usrpwd`,
//! `access_control`).
//!
//! * Every file is checked before zenoh sees it: a missing or unreadable
//!   certificate or key, a certificate that does not match its key, a malformed
//!   users file or role entry is an error naming the file or the rule. A TLS
//!   endpoint without a certificate, or a plaintext endpoint beyond loopback next
//!   to a TLS configuration, is refused: never a silent plaintext fallback.
//! * Passwords only ever live in files (zenoh's `user:password` dictionary on the
//!   listening side, one `user:password` line on the connecting side); they are
//!   read into the zenoh config at open time, never printed, never in `Debug`.
//! * Roles ([`ROLES`]): `viewer` may subscribe to `hipponav/<robot>/**` and query
//!   `hipponav/<robot>/map/**`; `operator` may also put `robot/cmd`. Everything
//!   else is denied (zenoh's `default_permission: deny`). Refusals are counted
//!   and remembered by [`acl_refusal_layer`] (see [`acl_refusals`]).
use crate::BusError;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

/// The role names a manifest may use, weakest first.
pub const ROLES: &[&str] = &["viewer", "operator"];

/// TLS material of one session (PEM files).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Tls {
    /// This node's certificate (chain). Needed to listen on `tls/`; on the
    /// connecting side only for mutual TLS.
    pub cert: Option<PathBuf>,
    /// The private key of `cert`.
    pub key: Option<PathBuf>,
    /// The CA that signed the other side: verifies the server when connecting,
    /// and the clients' certificates with `mutual`.
    pub ca: Option<PathBuf>,
    /// Mutual TLS: a listener requires a client certificate signed by `ca`.
    pub mutual: bool,
}

/// Authentication and access of a session. The default is the open,
/// loopback-only setup of the shipped manifests: nothing is checked.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Security {
    pub tls: Option<Tls>,
    /// Listening side: zenoh's user/password dictionary, one `user:password` a
    /// line. Once set, a peer without valid credentials cannot connect.
    pub users_file: Option<PathBuf>,
    /// Connecting side: a file holding this session's `user:password` (one line).
    pub credentials_file: Option<PathBuf>,
    /// role → user names (needs `users_file`). Empty: no access control.
    pub roles: BTreeMap<String, Vec<String>>,
    /// Robot id the role rules are written for (`hipponav/<robot>/**`).
    pub robot: String,
}

fn err(s: String) -> BusError {
    BusError::Zenoh(s)
}

/// `tcp/127.0.0.1:7447`, `tls/[::1]:7447`, `tcp/localhost:7447`: reachable from
/// this host only.
pub fn is_loopback_endpoint(ep: &str) -> bool {
    let addr = ep.split_once('/').map(|(_, a)| a).unwrap_or(ep);
    let addr = addr.split('#').next().unwrap_or(addr);
    addr.starts_with("127.") || addr.starts_with("[::1]") || addr.starts_with("localhost:")
}

fn proto(ep: &str) -> &str {
    ep.split_once('/').map(|(p, _)| p).unwrap_or("")
}

fn read(what: &str, p: &Path) -> Result<String, BusError> {
    std::fs::read_to_string(p).map_err(|e| err(format!("{what} {}: {e}", p.display())))
}

/// Parses `user:password` lines the way zenoh does; errors name the file and the
/// line number, never the line (it holds a password).
fn users_of(p: &Path) -> Result<Vec<(String, String)>, BusError> {
    let text = read("users file", p)?;
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate() {
        // No comments: zenoh's own parser would reject (or misread) them.
        let l = l.trim();
        if l.is_empty() {
            continue;
        }
        let bad = |why: &str| err(format!("users file {} line {}: {why}", p.display(), i + 1));
        let (u, pw) = l
            .split_once(':')
            .ok_or_else(|| bad("expected user:password"))?;
        let (u, pw) = (u.trim(), pw.trim());
        if u.is_empty() {
            return Err(bad("empty user name"));
        }
        if pw.is_empty() {
            return Err(bad("empty password"));
        }
        out.push((u.to_string(), pw.to_string()));
    }
    if out.is_empty() {
        return Err(err(format!(
            "users file {}: no user:password line",
            p.display()
        )));
    }
    Ok(out)
}

/// Checks that `cert` parses, `key` parses, and the key is the certificate's.
pub fn check_cert_and_key(cert: &Path, key: &Path) -> Result<(), BusError> {
    use rustls::pki_types::pem::PemObject;
    use rustls::pki_types::{CertificateDer, PrivateKeyDer};
    read("TLS certificate", cert)?;
    read("TLS key", key)?;
    let certs: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(cert)
        .and_then(|it| it.collect::<Result<_, _>>())
        .map_err(|e| err(format!("TLS certificate {}: {e}", cert.display())))?;
    if certs.is_empty() {
        return Err(err(format!(
            "TLS certificate {}: no PEM CERTIFICATE block",
            cert.display()
        )));
    }
    let der = PrivateKeyDer::from_pem_file(key)
        .map_err(|e| err(format!("TLS key {}: {e}", key.display())))?;
    let signer = rustls::crypto::ring::sign::any_supported_type(&der)
        .map_err(|e| err(format!("TLS key {}: {e}", key.display())))?;
    rustls::sign::CertifiedKey::new(certs, signer)
        .keys_match()
        .map_err(|e| {
            err(format!(
                "TLS certificate {} does not match the key {}: {e}",
                cert.display(),
                key.display()
            ))
        })
}

fn check_ca(ca: &Path) -> Result<(), BusError> {
    use rustls::pki_types::pem::PemObject;
    use rustls::pki_types::CertificateDer;
    read("TLS CA certificate", ca)?;
    let n = CertificateDer::pem_file_iter(ca)
        .and_then(|it| it.collect::<Result<Vec<_>, _>>())
        .map_err(|e| err(format!("TLS CA certificate {}: {e}", ca.display())))?
        .len();
    if n == 0 {
        return Err(err(format!(
            "TLS CA certificate {}: no PEM CERTIFICATE block",
            ca.display()
        )));
    }
    Ok(())
}

fn path_str(p: &Path) -> Result<String, BusError> {
    p.to_str()
        .map(String::from)
        .ok_or_else(|| err(format!("{}: path is not UTF-8", p.display())))
}

impl Security {
    /// Is anything configured (TLS, users, credentials or roles)?
    pub fn is_open(&self) -> bool {
        self.tls.is_none()
            && self.users_file.is_none()
            && self.credentials_file.is_none()
            && self.roles.is_empty()
    }

    /// Do the roles allow remote commands (an `operator` with at least one user)?
    pub fn operators(&self) -> &[String] {
        self.roles.get("operator").map(Vec::as_slice).unwrap_or(&[])
    }

    /// Every check that can be made before opening: files, certificate/key match,
    /// endpoints against the TLS setup, users and roles.
    pub fn check(&self, listen: &[String], connect: &[String]) -> Result<(), BusError> {
        let tls = self.tls.clone().unwrap_or_default();
        for ep in listen {
            if proto(ep) == "tls" && (tls.cert.is_none() || tls.key.is_none()) {
                return Err(err(format!(
                    "listen endpoint {ep} is TLS but no certificate and key are set (zenoh.tls.cert, zenoh.tls.key)"
                )));
            }
            if self.tls.is_some() && proto(ep) != "tls" && !is_loopback_endpoint(ep) {
                return Err(err(format!(
                    "listen endpoint {ep} is plaintext beyond loopback while TLS is configured: use tls/{}",
                    ep.split_once('/').map(|(_, a)| a).unwrap_or(ep)
                )));
            }
        }
        for ep in connect {
            if proto(ep) == "tls" && tls.ca.is_none() {
                return Err(err(format!(
                    "connect endpoint {ep} is TLS but no CA certificate is set to verify the server (zenoh.tls.ca)"
                )));
            }
        }
        match (&tls.cert, &tls.key) {
            (Some(c), Some(k)) => check_cert_and_key(c, k)?,
            (Some(c), None) => {
                return Err(err(format!(
                    "TLS certificate {} given without its key (zenoh.tls.key)",
                    c.display()
                )))
            }
            (None, Some(k)) => {
                return Err(err(format!(
                    "TLS key {} given without its certificate (zenoh.tls.cert)",
                    k.display()
                )))
            }
            (None, None) => {}
        }
        if let Some(ca) = &tls.ca {
            check_ca(ca)?;
        }
        if tls.mutual && tls.ca.is_none() {
            return Err(err(
                "mutual TLS needs the CA that signs the client certificates (zenoh.tls.ca)".into(),
            ));
        }
        if tls.mutual && !listen.is_empty() && !listen.iter().any(|e| proto(e) == "tls") {
            return Err(err(
                "mutual TLS is set but no listen endpoint is tls/HOST:PORT".into(),
            ));
        }
        if let Some(c) = &self.credentials_file {
            let users = users_of(c)?;
            if users.len() != 1 {
                return Err(err(format!(
                    "credentials file {}: expected exactly one user:password line, found {}",
                    c.display(),
                    users.len()
                )));
            }
        }
        let known = match &self.users_file {
            Some(f) => users_of(f)?.into_iter().map(|(u, _)| u).collect(),
            None => Vec::new(),
        };
        if !self.roles.is_empty() && self.users_file.is_none() {
            return Err(err(
                "roles need authenticated users: set zenoh.users (a user:password file)".into(),
            ));
        }
        for (role, users) in &self.roles {
            if !ROLES.contains(&role.as_str()) {
                return Err(err(format!(
                    "zenoh.roles.{role}: unknown role; expected one of {}",
                    ROLES.join(", ")
                )));
            }
            for u in users {
                let ok = !u.is_empty()
                    && u.chars()
                        .all(|c| c.is_ascii_alphanumeric() || "-_.@".contains(c));
                if !ok {
                    return Err(err(format!(
                        "zenoh.roles.{role}: user name {u:?} is malformed (letters, digits, - _ . @)"
                    )));
                }
                if !known.iter().any(|k| k == u) {
                    return Err(err(format!(
                        "zenoh.roles.{role}: user {u:?} is not in the users file {}",
                        self.users_file
                            .as_deref()
                            .map(|p| p.display().to_string())
                            .unwrap_or_default()
                    )));
                }
            }
        }
        if !self.roles.is_empty() && self.robot.is_empty() {
            return Err(err("roles need the robot id their rules are for".into()));
        }
        Ok(())
    }

    /// Writes this setup into `c` (after [`Security::check`]).
    pub(crate) fn apply(
        &self,
        c: &mut zenoh::Config,
        listen: &[String],
        connect: &[String],
    ) -> Result<(), BusError> {
        self.check(listen, connect)?;
        // Values may hold a password: errors name the key only.
        let set = |c: &mut zenoh::Config, k: &str, v: Value| {
            c.insert_json5(k, &v.to_string())
                .map_err(|e| err(format!("config {k}: {e}")))
        };
        if let Some(t) = &self.tls {
            if let Some(ca) = &t.ca {
                set(
                    c,
                    "transport/link/tls/root_ca_certificate",
                    json!(path_str(ca)?),
                )?;
            }
            if let (Some(cert), Some(key)) = (&t.cert, &t.key) {
                let (cert, key) = (path_str(cert)?, path_str(key)?);
                set(c, "transport/link/tls/listen_certificate", json!(cert))?;
                set(c, "transport/link/tls/listen_private_key", json!(key))?;
                // The same identity when this side connects (mutual TLS).
                set(c, "transport/link/tls/connect_certificate", json!(cert))?;
                set(c, "transport/link/tls/connect_private_key", json!(key))?;
            }
            set(c, "transport/link/tls/enable_mtls", json!(t.mutual))?;
        }
        if let Some(f) = &self.users_file {
            set(
                c,
                "transport/auth/usrpwd/dictionary_file",
                json!(path_str(f)?),
            )?;
        }
        if let Some(f) = &self.credentials_file {
            let (u, p) = users_of(f)?.remove(0);
            set(c, "transport/auth/usrpwd/user", json!(u))?;
            set(c, "transport/auth/usrpwd/password", json!(p))?;
        }
        if !self.roles.is_empty() {
            set(c, "access_control", acl(&self.robot, &self.roles))?;
        }
        Ok(())
    }

    /// What a remote host can do, one line per role (for `--dry-run` and logs).
    pub fn role_lines(&self) -> Vec<(String, String)> {
        let r = &self.robot;
        let mut out = Vec::new();
        if self.roles.is_empty() {
            let who = if self.users_file.is_some() {
                "any authenticated user"
            } else {
                "anyone who can connect"
            };
            out.push((
                who.to_string(),
                format!(
                    "subscribe hipponav/{r}/**, query, put (the bridge's own allow-list decides)"
                ),
            ));
            return out;
        }
        for role in ROLES {
            let Some(users) = self.roles.get(*role).filter(|u| !u.is_empty()) else {
                continue;
            };
            let what = match *role {
                "viewer" => format!("subscribe hipponav/{r}/**, query hipponav/{r}/map/**"),
                _ => format!(
                    "subscribe hipponav/{r}/**, query hipponav/{r}/map/**, put hipponav/{r}/robot/cmd"
                ),
            };
            out.push((format!("{role} ({})", users.join(", ")), what));
        }
        out.push(("everyone else".into(), "denied".into()));
        out
    }
}

/// Zenoh's `access_control` section for the roles: default deny; viewers (and
/// operators) subscribe to the robot's keys and query its map; operators also put
/// `robot/cmd`. The bridge's own subscriber is announced to every role (egress
/// `declare_subscriber`), so a refused put reaches the bridge and is counted.
pub fn acl(robot: &str, roles: &BTreeMap<String, Vec<String>>) -> Value {
    let all = format!("hipponav/{robot}/**");
    let map = format!("hipponav/{robot}/map/**");
    let cmd = format!("hipponav/{robot}/robot/cmd");
    let rules = json!([
        {"id": "watch-declare", "flows": ["ingress"], "permission": "allow",
         "messages": ["declare_subscriber"], "key_exprs": [all]},
        {"id": "watch-data", "flows": ["egress"], "permission": "allow",
         "messages": ["put", "delete", "declare_subscriber", "declare_queryable"], "key_exprs": [all]},
        {"id": "map-query", "flows": ["ingress"], "permission": "allow",
         "messages": ["query"], "key_exprs": [map]},
        {"id": "map-reply", "flows": ["egress"], "permission": "allow",
         "messages": ["reply"], "key_exprs": [map]},
        {"id": "command", "flows": ["ingress"], "permission": "allow",
         "messages": ["put"], "key_exprs": [cmd]},
    ]);
    // A user in both roles is an operator (one subject per user: see acl_refusal_layer).
    let ops: Vec<&String> = roles.get("operator").into_iter().flatten().collect();
    let viewers: Vec<&String> = roles
        .get("viewer")
        .into_iter()
        .flatten()
        .filter(|u| !ops.contains(u))
        .collect();
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    let watch = json!(["watch-declare", "watch-data", "map-query", "map-reply"]);
    if !viewers.is_empty() {
        subjects.push(json!({"id": "viewer", "usernames": viewers}));
        policies.push(json!({"id": "viewer", "rules": watch, "subjects": ["viewer"]}));
    }
    if !ops.is_empty() {
        subjects.push(json!({"id": "operator", "usernames": ops}));
        policies.push(json!({"id": "operator-watch", "rules": watch, "subjects": ["operator"]}));
        policies.push(
            json!({"id": "operator-command", "rules": ["command"], "subjects": ["operator"]}),
        );
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

// ------------------------------------------------------------------ refusals

static REFUSED: AtomicU64 = AtomicU64::new(0);
static LAST_REFUSAL: Mutex<Option<String>> = Mutex::new(None);

/// Messages refused by the access rules in this process so far, and zenoh's
/// description of the last one (`<zid> on <subject> is unauthorized to Put
/// (ingress) on hipponav/r1/robot/cmd`). Needs [`acl_refusal_layer`] installed.
pub fn acl_refusals() -> (u64, Option<String>) {
    let last = LAST_REFUSAL.lock().ok().and_then(|g| g.clone());
    (REFUSED.load(Ordering::Relaxed), last)
}

/// The zenoh module whose trace events report each access decision.
const ACL_TARGET: &str = "zenoh::net::routing::interceptor::access_control";

/// A tracing layer counting the refusals zenoh's access control reports. Zenoh
/// only says so in `trace` events of [`ACL_TARGET`] ("... is unauthorized to
/// Put (ingress) on KEY"); this layer listens to that one module (other callsites
/// stay disabled) and counts the ingress refusals. The wording is zenoh 1.10's;
/// tests/tests/launch_remote.rs fails if a zenoh upgrade changes it.
pub fn acl_refusal_layer<S>() -> impl tracing_subscriber::Layer<S>
where
    S: tracing::Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
{
    use tracing_subscriber::Layer;
    let only =
        tracing_subscriber::filter::Targets::new().with_target(ACL_TARGET, tracing::Level::TRACE);
    AclCounter.with_filter(only)
}

struct AclCounter;

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for AclCounter {
    fn on_event(
        &self,
        event: &tracing::Event<'_>,
        _ctx: tracing_subscriber::layer::Context<'_, S>,
    ) {
        struct Msg(String);
        impl tracing::field::Visit for Msg {
            fn record_debug(&mut self, f: &tracing::field::Field, v: &dyn std::fmt::Debug) {
                if f.name() == "message" {
                    self.0 = format!("{v:?}");
                }
            }
        }
        let mut m = Msg(String::new());
        event.record(&mut m);
        if m.0.contains("is unauthorized to") && m.0.contains("(ingress)") {
            REFUSED.fetch_add(1, Ordering::Relaxed);
            if let Ok(mut g) = LAST_REFUSAL.lock() {
                *g = Some(m.0);
            }
        }
    }
}

// ------------------------------------------------------------------ lab certificates

/// Files written by [`write_lab_certs`].
pub const LAB_FILES: &[&str] = &[
    "ca.pem",
    "ca.key",
    "server.pem",
    "server.key",
    "client.pem",
    "client.key",
];

/// A local CA, a server certificate for `hosts` (DNS names or IP addresses; the
/// names clients connect to) and a client certificate named `client`, as PEM
/// files in `dir` (see [`LAB_FILES`]). For a lab network, not for the internet:
/// keep `ca.key` private. Existing files are not overwritten.
pub fn write_lab_certs(
    dir: &Path,
    hosts: &[String],
    client: &str,
) -> Result<Vec<PathBuf>, BusError> {
    use rcgen::{
        BasicConstraints, CertificateParams, CertifiedIssuer, DnType, ExtendedKeyUsagePurpose,
        IsCa, KeyPair, KeyUsagePurpose,
    };
    let e = |what: &str, x: rcgen::Error| err(format!("creating the {what}: {x}"));
    std::fs::create_dir_all(dir).map_err(|x| err(format!("{}: {x}", dir.display())))?;
    for f in LAB_FILES {
        let p = dir.join(f);
        if p.exists() {
            return Err(err(format!(
                "{} exists: choose an empty directory (certificates are never overwritten)",
                p.display()
            )));
        }
    }
    let mut ca = CertificateParams::new(Vec::<String>::new()).map_err(|x| e("CA", x))?;
    ca.distinguished_name
        .push(DnType::CommonName, "hipponav lab CA");
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    let ca_key = KeyPair::generate().map_err(|x| e("CA key", x))?;
    let ca_pem_key = ca_key.serialize_pem();
    let issuer = CertifiedIssuer::self_signed(ca, ca_key).map_err(|x| e("CA", x))?;

    let leaf = |cn: &str, sans: Vec<String>, usage: ExtendedKeyUsagePurpose| {
        let mut p = CertificateParams::new(sans).map_err(|x| e(cn, x))?;
        p.distinguished_name.push(DnType::CommonName, cn);
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        p.extended_key_usages = vec![usage];
        let key = KeyPair::generate().map_err(|x| e(cn, x))?;
        let cert = p.signed_by(&key, &issuer).map_err(|x| e(cn, x))?;
        Ok::<_, BusError>((cert.pem(), key.serialize_pem()))
    };
    let (server, server_key) = leaf(
        "hipponav bridge",
        hosts.to_vec(),
        ExtendedKeyUsagePurpose::ServerAuth,
    )?;
    let (client_pem, client_key) = leaf(client, vec![], ExtendedKeyUsagePurpose::ClientAuth)?;
    let contents = [
        issuer.pem(),
        ca_pem_key,
        server,
        server_key,
        client_pem,
        client_key,
    ];
    let mut out = Vec::new();
    for (f, text) in LAB_FILES.iter().zip(contents) {
        let p = dir.join(f);
        write_private(&p, &text, f.ends_with(".key"))?;
        out.push(p);
    }
    Ok(out)
}

/// Writes `text`; keys readable by the owner only.
fn write_private(p: &Path, text: &str, private: bool) -> Result<(), BusError> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create_new(true);
    if private {
        o.mode(0o600);
    }
    o.open(p)
        .and_then(|mut f| f.write_all(text.as_bytes()))
        .map_err(|x| err(format!("writing {}: {x}", p.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lab() -> (tempfile::TempDir, PathBuf) {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("certs");
        write_lab_certs(&dir, &["localhost".into(), "127.0.0.1".into()], "laptop").unwrap();
        (d, dir)
    }

    fn server(dir: &Path) -> Security {
        Security {
            tls: Some(Tls {
                cert: Some(dir.join("server.pem")),
                key: Some(dir.join("server.key")),
                ca: Some(dir.join("ca.pem")),
                mutual: true,
            }),
            robot: "r1".into(),
            ..Default::default()
        }
    }

    fn listen() -> Vec<String> {
        vec!["tls/127.0.0.1:7447".into()]
    }

    #[test]
    fn lab_certificates_pass_the_checks_and_are_not_overwritten() {
        let (_d, dir) = lab();
        server(&dir).check(&listen(), &[]).unwrap();
        check_cert_and_key(&dir.join("client.pem"), &dir.join("client.key")).unwrap();
        let e = write_lab_certs(&dir, &["localhost".into()], "x").unwrap_err();
        assert!(e.to_string().contains("ca.pem exists"), "{e}");
    }

    #[test]
    fn missing_unreadable_or_mismatched_files_name_the_file() {
        let (_d, dir) = lab();
        let mut s = server(&dir);
        s.tls.as_mut().unwrap().cert = Some(dir.join("nope.pem"));
        let e = s.check(&listen(), &[]).unwrap_err().to_string();
        assert!(
            e.contains("TLS certificate") && e.contains("nope.pem"),
            "{e}"
        );

        let mut s = server(&dir);
        s.tls.as_mut().unwrap().key = Some(dir.join("client.key"));
        let e = s.check(&listen(), &[]).unwrap_err().to_string();
        assert!(
            e.contains("server.pem does not match the key") && e.contains("client.key"),
            "{e}"
        );

        let garbage = dir.join("garbage.pem");
        std::fs::write(&garbage, "not a certificate\n").unwrap();
        let mut s = server(&dir);
        s.tls.as_mut().unwrap().cert = Some(garbage.clone());
        let e = s.check(&listen(), &[]).unwrap_err().to_string();
        assert!(e.contains("garbage.pem"), "{e}");
        let mut s = server(&dir);
        s.tls.as_mut().unwrap().key = Some(garbage);
        let e = s.check(&listen(), &[]).unwrap_err().to_string();
        assert!(e.contains("TLS key") && e.contains("garbage.pem"), "{e}");

        let mut s = server(&dir);
        s.tls.as_mut().unwrap().ca = Some(dir.join("missing-ca.pem"));
        let e = s.check(&listen(), &[]).unwrap_err().to_string();
        assert!(e.contains("missing-ca.pem"), "{e}");
    }

    #[test]
    fn never_a_silent_plaintext_fallback() {
        let (_d, dir) = lab();
        // tls/ endpoint without certificate
        let e = Security::default()
            .check(&listen(), &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("tls/127.0.0.1:7447 is TLS"), "{e}");
        // plaintext beyond loopback next to TLS
        let e = server(&dir)
            .check(&["tcp/0.0.0.0:7447".into()], &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("use tls/0.0.0.0:7447"), "{e}");
        // loopback plaintext next to TLS is fine (local services)
        server(&dir)
            .check(
                &["tls/0.0.0.0:7447".into(), "tcp/127.0.0.1:7448".into()],
                &[],
            )
            .unwrap();
        // connecting over TLS without a CA
        let e = Security::default()
            .check(&[], &["tls/127.0.0.1:7447".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("no CA certificate"), "{e}");
    }

    #[test]
    fn malformed_users_and_roles_name_the_rule() {
        let (d, dir) = lab();
        let users = d.path().join("users.txt");
        std::fs::write(&users, "alice:secret-a\nbob:secret-b\n").unwrap();
        let mut s = server(&dir);
        s.users_file = Some(users.clone());
        s.roles.insert("viewer".into(), vec!["alice".into()]);
        s.roles.insert("operator".into(), vec!["bob".into()]);
        s.check(&listen(), &[]).unwrap();

        let mut bad = s.clone();
        bad.roles.insert("admin".into(), vec!["bob".into()]);
        let e = bad.check(&listen(), &[]).unwrap_err().to_string();
        assert!(e.contains("zenoh.roles.admin: unknown role"), "{e}");

        let mut bad = s.clone();
        bad.roles.insert("viewer".into(), vec!["carol".into()]);
        let e = bad.check(&listen(), &[]).unwrap_err().to_string();
        assert!(e.contains("user \"carol\" is not in the users file"), "{e}");

        let mut bad = s.clone();
        bad.roles.insert("viewer".into(), vec!["a b".into()]);
        let e = bad.check(&listen(), &[]).unwrap_err().to_string();
        assert!(e.contains("\"a b\" is malformed"), "{e}");

        std::fs::write(&users, "alice:secret-a\nbob\n").unwrap();
        let e = s.check(&listen(), &[]).unwrap_err().to_string();
        assert!(
            e.contains("users.txt line 2: expected user:password"),
            "{e}"
        );
        assert!(!e.contains("secret"), "a password in an error: {e}");

        let mut bad = server(&dir);
        bad.roles.insert("viewer".into(), vec!["alice".into()]);
        let e = bad.check(&listen(), &[]).unwrap_err().to_string();
        assert!(e.contains("set zenoh.users"), "{e}");
    }

    #[test]
    fn acl_denies_by_default_and_gives_commands_to_operators_only() {
        let mut roles = BTreeMap::new();
        roles.insert(
            "viewer".to_string(),
            vec!["alice".to_string(), "bob".to_string()],
        );
        roles.insert("operator".to_string(), vec!["bob".to_string()]);
        let a = acl("r1", &roles);
        assert_eq!(a["default_permission"], "deny");
        // bob is only an operator (one subject per user)
        assert_eq!(a["subjects"][0]["usernames"], json!(["alice"]));
        assert_eq!(a["subjects"][1]["usernames"], json!(["bob"]));
        let cmd = a["policies"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|p| p["rules"].as_array().unwrap().contains(&json!("command")))
            .map(|p| p["subjects"].clone())
            .collect::<Vec<_>>();
        assert_eq!(cmd, vec![json!(["operator"])]);
        // zenoh accepts it
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &a.to_string()).unwrap();
    }

    #[test]
    fn credentials_become_config_but_never_debug_output() {
        let d = tempfile::tempdir().unwrap();
        let cred = d.path().join("me.txt");
        std::fs::write(&cred, "alice:hunter2\n").unwrap();
        let s = Security {
            credentials_file: Some(cred),
            ..Default::default()
        };
        let mut c = zenoh::Config::default();
        s.apply(&mut c, &[], &["tcp/127.0.0.1:7447".into()])
            .unwrap();
        assert!(!format!("{s:?}").contains("hunter2"));
        let user = c.get_json("transport/auth/usrpwd/user").unwrap();
        assert_eq!(user, "\"alice\"");
    }
}
