//! Byte transports under the link: one enum over UDP, TCP and serial, opened from a
//! [`LinkAddress`]. They move bytes only; framing is `frame.rs`'s job, and which UDP sources
//! are the vehicle is `source.rs`'s.

use std::io;
use std::net::SocketAddr;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio_serial::SerialPortBuilderExt;

use super::address::LinkAddress;

pub enum Transport {
    Udp {
        socket: UdpSocket,
        /// udpout: fixed. udpin: the source the link locked on (`source.rs`), none before.
        peer: Option<SocketAddr>,
    },
    Tcp(TcpStream),
    /// tcpin keeps its listener so that a second client is accepted and closed at once, and
    /// counted, rather than left queued in the backlog (or refused by the kernel unseen).
    TcpIn {
        stream: TcpStream,
        listener: TcpListener,
        peer: SocketAddr,
    },
    Serial(tokio_serial::SerialStream),
}

/// What one read gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Received {
    /// Bytes from a stream (TCP, serial): connection-bound, nobody else can put bytes in it.
    Stream(usize),
    /// One datagram and who sent it; the source filter decides whether it is the vehicle's.
    Datagram(usize, SocketAddr),
    /// tcpin: another client connected while the peer is served; closed at once.
    RefusedConnection(SocketAddr),
}

impl Transport {
    /// Opens the transport once; the caller owns retry and backoff.
    pub async fn open(address: &LinkAddress) -> io::Result<Transport> {
        match address {
            LinkAddress::UdpIn(addr) => Ok(Transport::Udp {
                socket: UdpSocket::bind(addr).await?,
                peer: None,
            }),
            LinkAddress::UdpOut(host_port) => {
                let peer = tokio::net::lookup_host(host_port.as_str())
                    .await?
                    .next()
                    .ok_or_else(|| io::Error::new(io::ErrorKind::NotFound, host_port.clone()))?;
                let local: SocketAddr = if peer.is_ipv4() {
                    "0.0.0.0:0".parse().expect("literal address")
                } else {
                    "[::]:0".parse().expect("literal address")
                };
                Ok(Transport::Udp {
                    socket: UdpSocket::bind(local).await?,
                    peer: Some(peer),
                })
            }
            LinkAddress::TcpOut(host_port) => {
                let stream = TcpStream::connect(host_port.as_str()).await?;
                // Telemetry frames are small and latency matters more than throughput.
                stream.set_nodelay(true)?;
                Ok(Transport::Tcp(stream))
            }
            LinkAddress::TcpIn(addr) => {
                let listener = TcpListener::bind(addr).await?;
                let (stream, peer) = listener.accept().await?;
                stream.set_nodelay(true)?;
                Ok(Transport::TcpIn {
                    stream,
                    listener,
                    peer,
                })
            }
            LinkAddress::Serial { path, baud } => {
                let port = tokio_serial::new(path, *baud)
                    .data_bits(tokio_serial::DataBits::Eight)
                    .parity(tokio_serial::Parity::None)
                    .stop_bits(tokio_serial::StopBits::One)
                    .flow_control(tokio_serial::FlowControl::None)
                    .open_native_async()
                    .map_err(io::Error::from)?;
                Ok(Transport::Serial(port))
            }
        }
    }

    /// Reads some bytes. `Stream(0)` means the stream ended (TCP closed, serial unplugged).
    /// Cancel-safe, so it can sit in a `select!`.
    pub async fn read(&mut self, buf: &mut [u8]) -> io::Result<Received> {
        match self {
            Transport::Udp { socket, .. } => loop {
                let (n, from) = socket.recv_from(buf).await?;
                // A zero-length datagram is not end of stream, and carries nothing to frame.
                if n > 0 {
                    return Ok(Received::Datagram(n, from));
                }
            },
            Transport::Tcp(s) => s.read(buf).await.map(Received::Stream),
            Transport::TcpIn {
                stream, listener, ..
            } => loop {
                tokio::select! {
                    r = stream.read(buf) => return r.map(Received::Stream),
                    a = listener.accept() => match a {
                        // Dropping the stream closes it: one vehicle per link.
                        Ok((_, from)) => return Ok(Received::RefusedConnection(from)),
                        // A failed accept (the client gave up, no file descriptors left) is the
                        // stranger's problem, not the served link's.
                        // Paused a little, as a persistent error (EMFILE) comes back at once;
                        // the peer's bytes wait in the socket meanwhile.
                        Err(e) => {
                            tracing::debug!("link: accept: {e}");
                            tokio::time::sleep(std::time::Duration::from_millis(10)).await;
                        }
                    }
                }
            },
            Transport::Serial(s) => s.read(buf).await.map(Received::Stream),
        }
    }

    /// The address datagrams go to, or the connected client (none for serial and tcpout).
    pub fn peer(&self) -> Option<SocketAddr> {
        match self {
            Transport::Udp { peer, .. } => *peer,
            Transport::TcpIn { peer, .. } => Some(*peer),
            Transport::Tcp(s) => s.peer_addr().ok(),
            Transport::Serial(_) => None,
        }
    }

    /// udpin: send to the source the link locked on from now on.
    pub fn set_peer(&mut self, to: Option<SocketAddr>) {
        if let Transport::Udp { peer, .. } = self {
            *peer = to;
        }
    }

    /// Writes one frame. Returns `Ok(false)` when there is nobody to send to yet (udpin
    /// before the first datagram): the frame is dropped, and the caller counts it.
    pub async fn write_frame(&mut self, bytes: &[u8]) -> io::Result<bool> {
        match self {
            Transport::Udp { socket, peer, .. } => match peer {
                Some(p) => {
                    socket.send_to(bytes, *p).await?;
                    Ok(true)
                }
                None => Ok(false),
            },
            Transport::Tcp(s) | Transport::TcpIn { stream: s, .. } => {
                s.write_all(bytes).await.map(|_| true)
            }
            Transport::Serial(s) => s.write_all(bytes).await.map(|_| true),
        }
    }

    /// Whether a read error means the link is gone (reopen) rather than a passing hiccup.
    pub fn is_fatal(&self, error: &io::Error) -> bool {
        match self {
            // An ICMP "port unreachable" surfaces as ConnectionRefused on the next recv: the
            // peer is away, and the heartbeat watchdog is what decides the link is lost.
            Transport::Udp { .. } => !matches!(
                error.kind(),
                io::ErrorKind::ConnectionRefused
                    | io::ErrorKind::ConnectionReset
                    | io::ErrorKind::WouldBlock
                    | io::ErrorKind::Interrupted
            ),
            _ => !matches!(
                error.kind(),
                io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted | io::ErrorKind::TimedOut
            ),
        }
    }
}
