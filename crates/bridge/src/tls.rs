//! The run's certificate authority and the certificates of its bridges (mutual TLS).
//!
//! `--listen` creates, once per run directory, `RUN_DIR/tls/`: a certificate authority of the run
//! (an ECDSA P-256 key that never leaves that directory), the hub's certificate for the address it
//! listens on (its `subjectAltName`, which every actor host checks), and one certificate for the
//! actor hosts. The join bundle ([`Bundle`]) carries the authority's certificate and the actor
//! hosts' certificate and key, with the run id, the config hash and the hub's address: whoever
//! holds it can join this run, and nobody else can (the hub asks every peer for a certificate
//! signed by the run's authority). Keys and the bundle are owner-only (0600) in a 0700 directory.

use std::fs;
use std::io::Write as _;
use std::os::unix::fs::{DirBuilderExt as _, OpenOptionsExt as _, PermissionsExt as _};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use anyhow::{Context, bail};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};
use serde::{Deserialize, Serialize};

/// The hub's certificate's common name (an access-control subject).
pub const HUB_NAME: &str = "fulcrum-hub";
/// The actor hosts' certificate's common name (an access-control subject).
pub const PEER_NAME: &str = "fulcrum-actor-host";
/// How long the run's certificates are valid.
const VALIDITY: Duration = Duration::from_secs(365 * 24 * 3600);

/// The files of one side's TLS identity, as Zenoh reads them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    /// The run authority's certificate (PEM).
    pub ca: PathBuf,
    /// This side's certificate (PEM).
    pub certificate: PathBuf,
    /// This side's private key (PEM, owner-only).
    pub key: PathBuf,
}

/// What `RUN_DIR/tls/` records about itself.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Manifest {
    run_id: String,
    hub_host: String,
}

const MANIFEST: &str = "authority.toml";

/// The hub's identity in `dir` (`RUN_DIR/tls`) for run `run_id` listening on `hub_host`: made
/// on the first call, read on the next ones (a restarted bridge keeps the certificates the actor
/// hosts were given). A directory made for another run or another address is refused by name.
pub fn hub_identity(dir: &Path, run_id: &str, hub_host: &str) -> anyhow::Result<Identity> {
    let identity = Identity {
        ca: dir.join("ca.pem"),
        certificate: dir.join("hub.pem"),
        key: dir.join("hub-key.pem"),
    };
    let manifest_path = dir.join(MANIFEST);
    if manifest_path.exists() {
        let text = fs::read_to_string(&manifest_path)
            .with_context(|| format!("reading {}", manifest_path.display()))?;
        let manifest: Manifest = toml::from_str(&text)
            .with_context(|| format!("{} is damaged", manifest_path.display()))?;
        if manifest.run_id != run_id {
            bail!(
                "{} holds the certificates of run {}, not of this run ({run_id}); remove it to make new ones",
                dir.display(),
                manifest.run_id
            );
        }
        if manifest.hub_host != hub_host {
            bail!(
                "{} holds a hub certificate for {}, not for {hub_host}: the actor hosts check the hub's address; listen on {} or remove the directory (and hand out the new join bundle)",
                dir.display(),
                manifest.hub_host,
                manifest.hub_host
            );
        }
        for path in [&identity.ca, &identity.certificate, &identity.key] {
            if !path.exists() {
                bail!("{} is missing from {}", path.display(), dir.display());
            }
        }
        return Ok(identity);
    }
    create_dir(dir)?;
    let authority = Authority::new(run_id)?;
    let (hub_pem, hub_key) = authority.issue(HUB_NAME, Some(hub_host))?;
    let (peer_pem, peer_key) = authority.issue(PEER_NAME, None)?;
    write_private(&dir.join("ca-key.pem"), &authority.key.serialize_pem())?;
    write_public(&identity.ca, &authority.pem)?;
    write_public(&identity.certificate, &hub_pem)?;
    write_private(&identity.key, &hub_key)?;
    write_public(&dir.join("peer.pem"), &peer_pem)?;
    write_private(&dir.join("peer-key.pem"), &peer_key)?;
    // The manifest last: a directory without it was not finished and is made again.
    let manifest = Manifest {
        run_id: run_id.to_owned(),
        hub_host: hub_host.to_owned(),
    };
    write_public(&manifest_path, &toml::to_string(&manifest)?)?;
    Ok(identity)
}

/// The run's authority while it issues certificates.
struct Authority {
    key: KeyPair,
    pem: String,
    issuer: Issuer<'static, KeyPair>,
}

fn validity(params: &mut CertificateParams) -> anyhow::Result<()> {
    let now = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .context("the system clock is before 1970")?;
    let epoch = rcgen::date_time_ymd(1970, 1, 1);
    // A day of slack for clocks that disagree between hosts.
    params.not_before = epoch + now.saturating_sub(Duration::from_secs(24 * 3600));
    params.not_after = epoch + now + VALIDITY;
    Ok(())
}

impl Authority {
    fn new(run_id: &str) -> anyhow::Result<Self> {
        let mut params = CertificateParams::new(Vec::<String>::new())?;
        params.distinguished_name.push(
            DnType::CommonName,
            format!("fulcrum run {run_id} authority"),
        );
        params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
        validity(&mut params)?;
        let key = KeyPair::generate().context("generating the run authority's key")?;
        let pem = params.self_signed(&key)?.pem();
        let signing = KeyPair::from_pem(&key.serialize_pem())?;
        Ok(Self {
            key,
            pem,
            issuer: Issuer::new(params, signing),
        })
    }

    /// A certificate named `name` (for `host`, when it is a server's) and its key, as PEM.
    fn issue(&self, name: &str, host: Option<&str>) -> anyhow::Result<(String, String)> {
        let mut params =
            CertificateParams::new(host.map(str::to_owned).into_iter().collect::<Vec<_>>())
                .with_context(|| format!("{host:?} is not an IP address or a DNS name"))?;
        params.distinguished_name.push(DnType::CommonName, name);
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        validity(&mut params)?;
        let key = KeyPair::generate().with_context(|| format!("generating the key of {name}"))?;
        let certificate = params.signed_by(&key, &self.issuer)?;
        Ok((certificate.pem(), key.serialize_pem()))
    }
}

/// What an actor host needs to join a run: `fulcrum join` reads it (`--bundle FILE`).
#[derive(Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bundle {
    /// The bundle's format.
    pub format: u32,
    /// The run id every host of the run uses.
    pub run_id: String,
    /// The run's config hash, 16 hex digits (the config fetched from the hub must have it).
    pub config_hash: String,
    /// The hub's endpoint (`HOST:PORT`).
    pub hub: String,
    /// The certificates, or none for a hub that listens on plain TCP (`--insecure`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tls: Option<Credentials>,
}

/// What an actor host proves itself with, and checks the hub against.
#[derive(Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Credentials {
    /// The run authority's certificate (PEM).
    pub ca: String,
    /// The actor hosts' certificate (PEM).
    pub certificate: String,
    /// Its private key (PEM).
    pub key: String,
}

impl std::fmt::Debug for Bundle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the key.
        f.debug_struct("Bundle")
            .field("run_id", &self.run_id)
            .field("config_hash", &self.config_hash)
            .field("hub", &self.hub)
            .finish_non_exhaustive()
    }
}

/// The bundle format this build writes and reads.
pub const BUNDLE_FORMAT: u32 = 1;

impl std::fmt::Debug for Credentials {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the key.
        f.debug_struct("Credentials").finish_non_exhaustive()
    }
}

impl Credentials {
    /// Writes this identity into `dir` (owner-only) for Zenoh to read.
    pub fn install(&self, dir: &Path) -> anyhow::Result<Identity> {
        create_dir(dir)?;
        let identity = Identity {
            ca: dir.join("ca.pem"),
            certificate: dir.join("peer.pem"),
            key: dir.join("peer-key.pem"),
        };
        write_public(&identity.ca, &self.ca)?;
        write_public(&identity.certificate, &self.certificate)?;
        write_private(&identity.key, &self.key)?;
        Ok(identity)
    }
}

impl Bundle {
    /// The bundle of the hub identity in `dir` (made by [`hub_identity`]); with `dir` `None`, of
    /// a hub on plain TCP.
    pub fn of_hub(
        dir: Option<&Path>,
        run_id: &str,
        config_hash: u64,
        hub: &str,
    ) -> anyhow::Result<Self> {
        let tls = dir
            .map(|dir| -> anyhow::Result<Credentials> {
                let read = |name: &str| {
                    let path = dir.join(name);
                    fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))
                };
                Ok(Credentials {
                    ca: read("ca.pem")?,
                    certificate: read("peer.pem")?,
                    key: read("peer-key.pem")?,
                })
            })
            .transpose()?;
        Ok(Self {
            format: BUNDLE_FORMAT,
            run_id: run_id.to_owned(),
            config_hash: format!("{config_hash:016x}"),
            hub: hub.to_owned(),
            tls,
        })
    }

    /// Writes the bundle to `path`, owner-only.
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let text = format!(
            "# fulcrum join bundle of run {}: whoever holds this file can join the run. Keep it secret.\n{}",
            self.run_id,
            toml::to_string(self)?
        );
        write_private(path, &text)
    }

    /// Reads and checks the bundle at `path`.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = fs::read_to_string(path)
            .with_context(|| format!("reading the join bundle {}", path.display()))?;
        let bundle: Bundle = toml::from_str(&text)
            .with_context(|| format!("{} is not a join bundle", path.display()))?;
        if bundle.format != BUNDLE_FORMAT {
            bail!(
                "{} is a join bundle of format {}; this build reads format {BUNDLE_FORMAT}",
                path.display(),
                bundle.format
            );
        }
        bundle.config_hash()?;
        ipc::names::RunId::new(&bundle.run_id)
            .with_context(|| format!("{}: the run id", path.display()))?;
        bundle
            .hub
            .parse::<crate::endpoint::Endpoint>()
            .map_err(|e| anyhow::anyhow!("{}: the hub's {e}", path.display()))?;
        if let Some(tls) = &bundle.tls {
            for (what, pem, marker) in [
                ("authority certificate", &tls.ca, "CERTIFICATE"),
                ("certificate", &tls.certificate, "CERTIFICATE"),
                ("key", &tls.key, "PRIVATE KEY"),
            ] {
                if !pem.contains(&format!("-----BEGIN {marker}-----")) {
                    bail!("{}: its {what} is not PEM", path.display());
                }
            }
        }
        Ok(bundle)
    }

    /// The config hash the bundle names.
    pub fn config_hash(&self) -> anyhow::Result<u64> {
        if self.config_hash.len() != 16 {
            bail!(
                "the bundle's config hash {:?} is not 16 hex digits",
                self.config_hash
            );
        }
        u64::from_str_radix(&self.config_hash, 16)
            .with_context(|| format!("the bundle's config hash {:?} is not hex", self.config_hash))
    }
}

fn create_dir(dir: &Path) -> anyhow::Result<()> {
    fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
        .with_context(|| format!("creating {}", dir.display()))?;
    // An existing directory keeps its mode: take group and other access off it.
    fs::set_permissions(dir, fs::Permissions::from_mode(0o700))
        .with_context(|| format!("making {} owner-only", dir.display()))
}

/// Writes `text` to `path` atomically (a temporary file renamed over it) with `mode`.
fn write_with_mode(path: &Path, text: &str, mode: u32) -> anyhow::Result<()> {
    let tmp = path.with_extension("tmp");
    let _ = fs::remove_file(&tmp);
    let mut file = fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(mode)
        .open(&tmp)
        .with_context(|| format!("creating {}", tmp.display()))?;
    file.write_all(text.as_bytes())
        .and_then(|()| file.sync_all())
        .with_context(|| format!("writing {}", tmp.display()))?;
    fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))
}

fn write_private(path: &Path, text: &str) -> anyhow::Result<()> {
    write_with_mode(path, text, 0o600)
}

fn write_public(path: &Path, text: &str) -> anyhow::Result<()> {
    write_with_mode(path, text, 0o644)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hub_identity_is_made_once_with_private_keys_and_its_bundle_round_trips() {
        let dir = tempfile::tempdir().expect("tempdir");
        let tls = dir.path().join("tls");
        let first = hub_identity(&tls, "r1", "10.99.0.1").expect("made");
        let ca = fs::read_to_string(&first.ca).expect("ca");
        assert!(ca.starts_with("-----BEGIN CERTIFICATE-----"));
        // Made again: the same files, untouched.
        let again = hub_identity(&tls, "r1", "10.99.0.1").expect("read");
        assert_eq!(first, again);
        assert_eq!(fs::read_to_string(&again.ca).expect("ca"), ca);
        for (name, mode) in [
            ("ca-key.pem", 0o600),
            ("hub-key.pem", 0o600),
            ("peer-key.pem", 0o600),
            ("hub.pem", 0o644),
        ] {
            let got = fs::metadata(tls.join(name))
                .expect(name)
                .permissions()
                .mode()
                & 0o777;
            assert_eq!(got, mode, "{name}");
        }
        assert_eq!(
            fs::metadata(&tls).expect("dir").permissions().mode() & 0o777,
            0o700
        );
        // Another run, another address: refused by name.
        let err = hub_identity(&tls, "r2", "10.99.0.1").expect_err("another run");
        assert!(format!("{err:#}").contains("run r1"), "{err:#}");
        let err = hub_identity(&tls, "r1", "10.99.0.7").expect_err("another address");
        assert!(format!("{err:#}").contains("10.99.0.1"), "{err:#}");

        let bundle = Bundle::of_hub(Some(&tls), "r1", 0xfeed, "10.99.0.1:7447").expect("bundle");
        let path = dir.path().join("join.bundle");
        bundle.write(&path).expect("write");
        assert_eq!(
            fs::metadata(&path).expect("bundle").permissions().mode() & 0o777,
            0o600
        );
        let read = Bundle::read(&path).expect("read");
        assert_eq!(read, bundle);
        assert_eq!(read.config_hash().expect("hash"), 0xfeed);
        assert!(
            !format!("{read:?}").contains("PRIVATE"),
            "the key stays out of logs"
        );

        // Damaged bundles are refused, naming the problem.
        for (from, to, says) in [
            ("format = 1", "format = 9", "format 9"),
            ("BEGIN PRIVATE KEY", "BEGIN NOTHING", "key is not PEM"),
            ("000000000000feed", "feed", "16 hex digits"),
            ("10.99.0.1:7447", "10.99.0.1", "no port"),
        ] {
            let text = fs::read_to_string(&path).expect("text").replace(from, to);
            let bad = dir.path().join("bad.bundle");
            fs::write(&bad, text).expect("write");
            let err = Bundle::read(&bad).expect_err(says);
            assert!(format!("{err:#}").contains(says), "{says}: {err:#}");
        }
        let err = Bundle::read(&dir.path().join("none")).expect_err("missing");
        assert!(format!("{err:#}").contains("none"), "{err:#}");
    }
}
