//! Connection strings as MAVProxy users write them, parsed into a typed address.
//!
//! MAVProxy's `tcp:host:port` is a client; the mavlink crate calls that `tcpout`. Both spellings
//! are accepted, and so is the crate's `tcpin` (a listener, handy for tests).

use std::fmt;
use std::net::SocketAddr;
use std::str::FromStr;

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum AddressError {
    #[error("connection string `{0}`: expected one of serial:PATH:BAUD, udpin:IP:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:IP:PORT")]
    UnknownScheme(String),
    #[error("connection string `{text}`: expected {expected}, got `{got}`")]
    BadPart {
        text: String,
        expected: &'static str,
        got: String,
    },
}

/// Where the link goes. Host names are kept as text and resolved at each (re)connect, so a
/// peer whose address changes while we back off is still found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkAddress {
    /// A serial port, 8N1, no flow control (what ArduPilot's SERIALn ports speak).
    Serial { path: String, baud: u32 },
    /// Listen for datagrams; replies go to the source locked on by its vehicle HEARTBEAT
    /// (`source.rs`).
    UdpIn(SocketAddr),
    /// Send datagrams to a fixed peer, and read its replies.
    UdpOut(String),
    /// TCP client.
    TcpOut(String),
    /// TCP server serving one peer; a second client is closed at once.
    TcpIn(SocketAddr),
}

impl LinkAddress {
    /// Whether this end can speak before it has heard anything (udpin cannot: it has no peer).
    pub fn can_send_first(&self) -> bool {
        !matches!(self, LinkAddress::UdpIn(_))
    }
}

fn bad(text: &str, expected: &'static str, got: &str) -> AddressError {
    AddressError::BadPart {
        text: text.to_string(),
        expected,
        got: got.to_string(),
    }
}

fn socket_addr(text: &str, rest: &str) -> Result<SocketAddr, AddressError> {
    rest.parse()
        .map_err(|_| bad(text, "IP:PORT (e.g. 0.0.0.0:14550)", rest))
}

fn host_port(text: &str, rest: &str) -> Result<String, AddressError> {
    match rest.rsplit_once(':') {
        Some((host, port)) if !host.is_empty() && port.parse::<u16>().is_ok() => {
            Ok(rest.to_string())
        }
        _ => Err(bad(text, "HOST:PORT (e.g. 127.0.0.1:5760)", rest)),
    }
}

impl FromStr for LinkAddress {
    type Err = AddressError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let text = text.trim();
        let Some((scheme, rest)) = text.split_once(':') else {
            return Err(AddressError::UnknownScheme(text.to_string()));
        };
        match scheme {
            "serial" => {
                let Some((path, baud)) = rest.rsplit_once(':') else {
                    return Err(bad(text, "PATH:BAUD (e.g. /dev/ttyACM0:921600)", rest));
                };
                let baud: u32 = baud
                    .parse()
                    .ok()
                    .filter(|b| *b > 0)
                    .ok_or_else(|| bad(text, "a baud rate such as 921600", baud))?;
                if path.is_empty() {
                    return Err(bad(text, "a device path", path));
                }
                Ok(LinkAddress::Serial {
                    path: path.to_string(),
                    baud,
                })
            }
            // MAVProxy treats a bare `udp:` as a listener.
            "udpin" | "udp" => Ok(LinkAddress::UdpIn(socket_addr(text, rest)?)),
            "udpout" => Ok(LinkAddress::UdpOut(host_port(text, rest)?)),
            "tcp" | "tcpout" => Ok(LinkAddress::TcpOut(host_port(text, rest)?)),
            "tcpin" => Ok(LinkAddress::TcpIn(socket_addr(text, rest)?)),
            _ => Err(AddressError::UnknownScheme(text.to_string())),
        }
    }
}

impl fmt::Display for LinkAddress {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LinkAddress::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
            LinkAddress::UdpIn(a) => write!(f, "udpin:{a}"),
            LinkAddress::UdpOut(a) => write!(f, "udpout:{a}"),
            LinkAddress::TcpOut(a) => write!(f, "tcp:{a}"),
            LinkAddress::TcpIn(a) => write!(f, "tcpin:{a}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_mavproxy_forms() {
        assert_eq!(
            "serial:/dev/ttyACM0:921600".parse::<LinkAddress>(),
            Ok(LinkAddress::Serial {
                path: "/dev/ttyACM0".into(),
                baud: 921600
            })
        );
        assert_eq!(
            "udpin:0.0.0.0:14550".parse::<LinkAddress>(),
            Ok(LinkAddress::UdpIn("0.0.0.0:14550".parse().unwrap()))
        );
        assert_eq!(
            "udpout:localhost:14550".parse::<LinkAddress>(),
            Ok(LinkAddress::UdpOut("localhost:14550".into()))
        );
        assert_eq!(
            "tcp:127.0.0.1:5760".parse::<LinkAddress>(),
            Ok(LinkAddress::TcpOut("127.0.0.1:5760".into()))
        );
        for s in [
            "serial:/dev/ttyACM0:921600",
            "udpin:0.0.0.0:14550",
            "tcp:127.0.0.1:5760",
        ] {
            assert_eq!(s.parse::<LinkAddress>().unwrap().to_string(), s);
        }
    }

    #[test]
    fn rejects_with_a_message_that_names_the_part() {
        let e = "serial:/dev/ttyACM0:fast"
            .parse::<LinkAddress>()
            .unwrap_err();
        assert!(e.to_string().contains("baud"), "{e}");
        let e = "udpin:0.0.0.0".parse::<LinkAddress>().unwrap_err();
        assert!(e.to_string().contains("IP:PORT"), "{e}");
        let e = "tcp:host:99999".parse::<LinkAddress>().unwrap_err();
        assert!(e.to_string().contains("HOST:PORT"), "{e}");
        assert!(matches!(
            "ftp:x:1".parse::<LinkAddress>(),
            Err(AddressError::UnknownScheme(_))
        ));
        assert!("".parse::<LinkAddress>().is_err());
    }
}
