//! Byte transports under the link: one enum over UDP, TCP and serial, opened from a
//! [`LinkAddress`]. They move bytes only; framing is `frame.rs`'s job.

use std::io;
use std::net::SocketAddr;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio_serial::SerialPortBuilderExt;

use super::address::LinkAddress;

pub enum Transport {
    Udp {
        socket: UdpSocket,
        /// udpout: fixed. udpin: the sender of the latest datagram (MAVProxy's behaviour).
        peer: Option<SocketAddr>,
        follow_sender: bool,
    },
    Tcp(TcpStream),
    Serial(tokio_serial::SerialStream),
}

impl Transport {
    /// Opens the transport once; the caller owns retry and backoff.
    pub async fn open(address: &LinkAddress) -> io::Result<Transport> {
        match address {
            LinkAddress::UdpIn(addr) => Ok(Transport::Udp {
                socket: UdpSocket::bind(addr).await?,
                peer: None,
                follow_sender: true,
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
                    follow_sender: false,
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
                let (stream, _) = listener.accept().await?;
                stream.set_nodelay(true)?;
                Ok(Transport::Tcp(stream))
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

    /// Reads some bytes. `Ok(0)` means the stream ended (TCP closed, serial unplugged).
    /// Cancel-safe, so it can sit in a `select!`.
    pub async fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        match self {
            Transport::Udp {
                socket,
                peer,
                follow_sender,
            } => loop {
                let (n, from) = socket.recv_from(buf).await?;
                if *follow_sender {
                    *peer = Some(from);
                }
                // A zero-length datagram is not end of stream.
                if n > 0 {
                    return Ok(n);
                }
            },
            Transport::Tcp(s) => s.read(buf).await,
            Transport::Serial(s) => s.read(buf).await,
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
            Transport::Tcp(s) => s.write_all(bytes).await.map(|_| true),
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
