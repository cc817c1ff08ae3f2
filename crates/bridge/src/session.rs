//! The bridge's Zenoh session: an explicit config, safe by default.
//!
//! Zenoh's defaults suit a trusted LAN, not us (MULTIHOST-NOTES.md §2.2): multicast and gossip
//! scouting with autoconnect, a peer listening on every interface, no authentication, messages of
//! up to 1 GiB. The bridge's session is a peer with scouting off that listens on exactly one
//! address (the hub) or on none (an actor host, which connects to the hub and retries when the
//! link breaks); its links are QUIC — TLS 1.3 with a certificate on both sides, signed by the
//! run's authority ([`crate::tls`]) — (Zenoh's TLS-over-TCP link is unsound in 1.10:
//! eclipse-zenoh/zenoh#2557); an access-control list denies every key outside the run's; and
//! a received message larger than twice the run's largest (and 64 KiB) is refused by Zenoh
//! before it is decoded.
//! Plain TCP only with `--insecure`, said in the log.

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, bail};
use zenoh::Wait as _;

use crate::keys::Keys;
use crate::tls::{Bundle, HUB_NAME, Identity, PEER_NAME};

pub use crate::endpoint::Endpoint;

/// How the link is secured.
#[derive(Debug, Clone)]
pub enum Security {
    /// Mutual TLS with the run's certificates.
    Tls(Identity),
    /// Plain TCP, no authentication (`--insecure`).
    Insecure,
}

impl Security {
    /// The Zenoh link protocol: QUIC (TLS 1.3 over UDP, both sides' certificates checked) or
    /// plain TCP.
    fn protocol(&self) -> &'static str {
        match self {
            Security::Tls(_) => "quic",
            Security::Insecure => "tcp",
        }
    }
}

/// Which side of the star this session is.
#[derive(Debug, Clone)]
pub enum Side {
    /// The learner's host: listens on one endpoint.
    Hub(Endpoint),
    /// An actor host: connects to the hub's endpoint.
    Spoke(Endpoint),
}

/// What else the session is told.
#[derive(Debug, Clone, Copy)]
pub struct Tuning {
    /// The largest message a peer may send (larger ones are refused on arrival).
    pub max_message_size: usize,
    /// A silent peer is declared gone after this (its liveliness tokens are withdrawn).
    pub lease: Duration,
    /// An actor host gives up its first connection after this.
    pub connect_timeout: Duration,
}

fn json(value: impl serde::Serialize) -> String {
    serde_json::to_string(&value).unwrap_or_default()
}

/// The session's Zenoh config (a function of its own so a test can read it).
pub fn config(
    side: &Side,
    security: &Security,
    keys: &Keys,
    tuning: Tuning,
) -> anyhow::Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let mut set = |key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow::anyhow!("zenoh config {key} = {value}: {}", zenoh_message(&e)))
    };
    let proto = security.protocol();
    set("mode", json("peer"))?;
    set("scouting/multicast/enabled", "false".into())?;
    set("scouting/gossip/enabled", "false".into())?;
    set("adminspace/enabled", "false".into())?;
    set("transport/link/protocols", json([proto]))?;
    set(
        "transport/link/rx/max_message_size",
        tuning.max_message_size.to_string(),
    )?;
    set(
        "transport/link/tx/lease",
        tuning.lease.as_millis().to_string(),
    )?;
    match side {
        Side::Hub(at) => {
            set("listen/endpoints", json([format!("{proto}/{at}")]))?;
            set("connect/endpoints", "[]".into())?;
        }
        Side::Spoke(hub) => {
            // No listening socket at all: an actor host only connects.
            set("listen/endpoints", "[]".into())?;
            set("connect/endpoints", json([format!("{proto}/{hub}")]))?;
            set(
                "connect/timeout_ms",
                json(serde_json::json!({"peer": tuning.connect_timeout.as_millis() as u64})),
            )?;
            set(
                "connect/exit_on_failure",
                json(serde_json::json!({"peer": true})),
            )?;
            set(
                "connect/retry",
                json(serde_json::json!({
                    "period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2
                })),
            )?;
        }
    }
    if let Security::Tls(id) = security {
        let path = |p: &Path| json(p.to_string_lossy());
        set("transport/link/tls/root_ca_certificate", path(&id.ca))?;
        set("transport/link/tls/enable_mtls", "true".into())?;
        set("transport/link/tls/verify_name_on_connect", "true".into())?;
        set("transport/link/tls/close_link_on_expiration", "true".into())?;
        match side {
            Side::Hub(_) => {
                set(
                    "transport/link/tls/listen_certificate",
                    path(&id.certificate),
                )?;
                set("transport/link/tls/listen_private_key", path(&id.key))?;
            }
            Side::Spoke(_) => {
                set(
                    "transport/link/tls/connect_certificate",
                    path(&id.certificate),
                )?;
                set("transport/link/tls/connect_private_key", path(&id.key))?;
            }
        }
    }
    // Deny every key but the run's, to and from every peer.
    let mut subject = serde_json::json!({"id": "run-hosts"});
    if let Security::Tls(_) = security {
        subject["cert_common_names"] = serde_json::json!([HUB_NAME, PEER_NAME]);
    } else {
        subject["interfaces"] = serde_json::json!(interfaces());
    }
    let acl = serde_json::json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": [{
            "id": "the-run",
            "messages": [
                "put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber",
            ],
            "flows": ["egress", "ingress"],
            "permission": "allow",
            "key_exprs": [keys.all()],
        }],
        "subjects": [subject],
        "policies": [{"rules": ["the-run"], "subjects": ["run-hosts"]}],
    });
    set("access_control", acl.to_string())?;
    Ok(c)
}

/// The network interfaces of this host (an insecure session's access-control subjects: every
/// interface, since there is no certificate to name a peer by).
fn interfaces() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir("/sys/class/net")
        .map(|dir| {
            dir.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    if names.is_empty() {
        names.push("lo".into());
    }
    names
}

/// Opens the session. A hub whose port is taken, or an actor host that cannot reach its hub
/// within the connect timeout, is an error naming the endpoint.
/// A Zenoh error as a user reads it: its message and causes, without the source location Zenoh
/// appends to each (`… at /…/zenoh-1.10.2/src/net/runtime/orchestrator.rs:388.`), which says
/// where in a dependency it was raised, not what went wrong.
pub fn zenoh_message(e: &impl std::fmt::Display) -> String {
    let text = e.to_string();
    let mut out = String::with_capacity(text.len());
    let mut rest = text.as_str();
    while let Some(at) = rest.find(" at ") {
        let after = &rest[at + 4..];
        let end = after.find(char::is_whitespace).unwrap_or(after.len());
        if is_source_location(&after[..end]) {
            out.push_str(&rest[..at]);
            rest = &after[end..];
        } else {
            out.push_str(&rest[..at + 4]);
            rest = after;
        }
    }
    out.push_str(rest);
    out
}

/// `path/to/file.rs:123`, with or without a full stop after it.
fn is_source_location(token: &str) -> bool {
    let token = token.strip_suffix('.').unwrap_or(token);
    token.rsplit_once(':').is_some_and(|(path, line)| {
        path.ends_with(".rs") && !line.is_empty() && line.bytes().all(|b| b.is_ascii_digit())
    })
}

pub fn open(
    side: &Side,
    security: &Security,
    keys: &Keys,
    tuning: Tuning,
) -> anyhow::Result<zenoh::Session> {
    if let Security::Insecure = security {
        tracing::warn!(
            "the bridge's link is plain TCP: no authentication and no encryption (--insecure); anyone who can reach it can read and feed this run"
        );
    }
    let config = config(side, security, keys, tuning)?;
    match zenoh::open(config).wait() {
        Ok(session) => Ok(session),
        Err(e) => match side {
            Side::Hub(at) => bail!(
                "cannot listen on {at} ({}): {} (is the port in use, or the address not this host's?)",
                security.protocol(),
                zenoh_message(&e)
            ),
            Side::Spoke(hub) => Err(anyhow::anyhow!("{}", zenoh_message(&e))).with_context(|| {
                format!(
                    "cannot reach the hub at {hub} within {:.0} s ({}{})",
                    tuning.connect_timeout.as_secs_f64(),
                    security.protocol(),
                    if matches!(security, Security::Tls(_)) {
                        "; a hub of another run, or a certificate it does not accept, fails the same way"
                    } else {
                        ""
                    }
                )
            }),
        },
    }
}

/// How an actor host secures its link, from its bundle (read from `path`, if any) and
/// `--insecure`: TLS with the bundle's certificates (written into `dir`), or plain TCP only when
/// both the hub's bundle and the flag say so.
pub fn security(
    bundle: Option<(&Bundle, &Path)>,
    insecure: bool,
    dir: &Path,
) -> anyhow::Result<Security> {
    match (bundle, insecure) {
        (
            Some((
                Bundle {
                    tls: Some(credentials),
                    ..
                },
                _,
            )),
            false,
        ) => Ok(Security::Tls(credentials.install(dir)?)),
        (Some((Bundle { tls: Some(_), .. }, path)), true) => bail!(
            "{} holds this run's certificates: the hub speaks TLS, drop --insecure",
            path.display()
        ),
        (Some((Bundle { tls: None, .. }, _)) | None, true) => Ok(Security::Insecure),
        (Some((Bundle { tls: None, .. }, path)), false) => bail!(
            "{} is the bundle of a hub on plain TCP: join it only with --insecure",
            path.display()
        ),
        (None, false) => bail!(
            "an actor host needs the run's join bundle (--bundle FILE: a copy of the hub's RUN_DIR/tls/join.bundle), or --insecure for a hub on plain TCP"
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_zenoh_error_is_shown_without_its_source_locations() {
        let raw = "Unable to connect to any of [tls/10.99.0.1:7447]!  at /root/.cargo/registry/src/index.crates.io-1949cf8c6b5b557f/zenoh-1.10.2/src/net/runtime/orchestrator.rs:388. - Caused by handshake refused at src/x.rs:12.";
        assert_eq!(
            zenoh_message(&raw),
            "Unable to connect to any of [tls/10.99.0.1:7447]!  - Caused by handshake refused"
        );
        // Words after " at " that are no source location stay.
        let plain = "no route at 10.99.0.1:7447 at this time";
        assert_eq!(zenoh_message(&plain), plain);
    }

    #[test]
    fn endpoints_parse_and_bad_ones_are_named() {
        for (text, host, port) in [
            ("10.99.0.1:7447", "10.99.0.1", 7447),
            ("[::1]:9", "::1", 9),
            ("hub.example.org:7447", "hub.example.org", 7447),
            ("localhost:1", "localhost", 1),
        ] {
            let e: Endpoint = text.parse().expect(text);
            assert_eq!((e.host.as_str(), e.port), (host, port), "{text}");
            assert_eq!(e.to_string(), text);
        }
        for (text, says) in [
            ("10.99.0.1", "no port"),
            ("10.99.0.1:0", "no valid port"),
            ("10.99.0.1:70000", "no valid port"),
            ("10.99.0.1:x", "no valid port"),
            (":7447", "neither"),
            ("a b:7447", "neither"),
            ("-a.b:7447", "neither"),
            ("[10.0.0.1]:7447", "bracketed"),
            ("::1:7447", "brackets"),
            ("tls/10.0.0.1:7447", "neither"),
        ] {
            let err = text.parse::<Endpoint>().expect_err(text);
            assert!(err.contains(says) && err.contains(text), "{text}: {err}");
        }
    }
}
