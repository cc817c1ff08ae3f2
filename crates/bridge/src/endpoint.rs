//! Where a bridge listens or connects: `HOST:PORT`, checked when it is read.

use std::net::IpAddr;

/// `HOST:PORT` of the hub: an IP address (IPv6 in brackets) or a DNS name, and a port.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    /// The address or name, without brackets.
    pub host: String,
    /// The port.
    pub port: u16,
}

impl std::str::FromStr for Endpoint {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let bad =
            |why: &str| format!("endpoint {text:?} {why}; expected HOST:PORT, e.g. 10.0.0.5:7447");
        let (host, port) = text.rsplit_once(':').ok_or_else(|| bad("has no port"))?;
        let port: u16 = port
            .parse()
            .ok()
            .filter(|p| *p > 0)
            .ok_or_else(|| bad("has no valid port (1 to 65535)"))?;
        let host = match host.strip_prefix('[').and_then(|h| h.strip_suffix(']')) {
            Some(v6) => {
                v6.parse::<std::net::Ipv6Addr>()
                    .map_err(|_| bad("has a bracketed host that is no IPv6 address"))?;
                v6.to_owned()
            }
            None if host.parse::<IpAddr>().is_ok() => {
                if host.contains(':') {
                    return Err(bad("needs brackets around its IPv6 address"));
                }
                host.to_owned()
            }
            None => {
                let dns = !host.is_empty()
                    && host.len() <= 253
                    && host.split('.').all(|label| {
                        !label.is_empty()
                            && label.len() <= 63
                            && label
                                .bytes()
                                .all(|b| b.is_ascii_alphanumeric() || b == b'-')
                            && !label.starts_with('-')
                            && !label.ends_with('-')
                    });
                if !dns {
                    return Err(bad(
                        "has a host that is neither an IP address nor a DNS name",
                    ));
                }
                host.to_owned()
            }
        };
        Ok(Self { host, port })
    }
}

impl Endpoint {
    /// True for 0.0.0.0 or [::] (every address of the host): not an address a peer can check a
    /// certificate against.
    pub fn is_unspecified(&self) -> bool {
        self.host
            .parse::<IpAddr>()
            .is_ok_and(|ip| ip.is_unspecified())
    }
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.host.contains(':') {
            write!(f, "[{}]:{}", self.host, self.port)
        } else {
            write!(f, "{}:{}", self.host, self.port)
        }
    }
}
