//! A TCP proxy on loopback that delays every byte by a one-way delay (plus jitter), and can cut
//! every connection through it and refuse new ones until restored: a network for tests and for
//! `coordinator bench --part fleet`, since this machine's kernel has no `tc netem`.
//!
//! Each direction of each connection has a reader that stamps what it reads with the time it may
//! be delivered, and a writer that delivers it no earlier; stamps never decrease, so jitter
//! delays bytes without reordering them, as on a real TCP path. Throughput is not limited.

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the proxy does to traffic; changed at any time through [`LatencyProxy`].
struct Shape {
    delay_us: AtomicU64,
    jitter_us: AtomicU64,
    cut: AtomicBool,
    stopped: AtomicBool,
    /// Sockets of open connections, to cut them.
    open: Mutex<Vec<TcpStream>>,
}

/// A running proxy; stops (and drops every connection) when dropped.
pub struct LatencyProxy {
    address: SocketAddr,
    shape: Arc<Shape>,
}

impl LatencyProxy {
    /// Listens on a free loopback port and forwards each connection to `upstream`, each byte
    /// delayed by `delay` one way.
    pub fn start(upstream: SocketAddr, delay: Duration) -> std::io::Result<Self> {
        let listener = TcpListener::bind("127.0.0.1:0")?;
        let address = listener.local_addr()?;
        let shape = Arc::new(Shape {
            delay_us: AtomicU64::new(delay.as_micros() as u64),
            jitter_us: AtomicU64::new(0),
            cut: AtomicBool::new(false),
            stopped: AtomicBool::new(false),
            open: Mutex::new(Vec::new()),
        });
        let s = shape.clone();
        std::thread::spawn(move || accept_loop(listener, upstream, s));
        Ok(Self { address, shape })
    }

    /// Where clients connect.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// The proxy as a Zenoh endpoint (`tcp/127.0.0.1:PORT`).
    pub fn endpoint(&self) -> String {
        format!("tcp/{}", self.address)
    }

    pub fn set_delay(&self, delay: Duration) {
        self.shape.delay_us.store(delay.as_micros() as u64, Ordering::SeqCst);
    }

    /// Adds up to `jitter` (uniform) to each chunk's delay, never reordering bytes.
    pub fn set_jitter(&self, jitter: Duration) {
        self.shape.jitter_us.store(jitter.as_micros() as u64, Ordering::SeqCst);
    }

    /// Cuts every connection now and refuses new ones until [`Self::restore`].
    pub fn cut(&self) {
        self.shape.cut.store(true, Ordering::SeqCst);
        close_all(&self.shape);
    }

    pub fn restore(&self) {
        self.shape.cut.store(false, Ordering::SeqCst);
    }
}

impl Drop for LatencyProxy {
    fn drop(&mut self) {
        self.shape.stopped.store(true, Ordering::SeqCst);
        close_all(&self.shape);
        // Wake the accept loop so that it sees `stopped`.
        let _ = TcpStream::connect(self.address);
    }
}

fn close_all(shape: &Shape) {
    let mut open = shape.open.lock().unwrap_or_else(|e| e.into_inner());
    for socket in open.drain(..) {
        let _ = socket.shutdown(Shutdown::Both);
    }
}

fn accept_loop(listener: TcpListener, upstream: SocketAddr, shape: Arc<Shape>) {
    for client in listener.incoming() {
        if shape.stopped.load(Ordering::SeqCst) {
            return;
        }
        let Ok(client) = client else { continue };
        if shape.cut.load(Ordering::SeqCst) {
            // Cut off: the connection is refused as a dead link would, at once.
            let _ = client.shutdown(Shutdown::Both);
            continue;
        }
        let Ok(server) = TcpStream::connect(upstream) else {
            let _ = client.shutdown(Shutdown::Both);
            continue;
        };
        let _ = (client.set_nodelay(true), server.set_nodelay(true));
        if let (Ok(c), Ok(s)) = (client.try_clone(), server.try_clone()) {
            let mut open = shape.open.lock().unwrap_or_else(|e| e.into_inner());
            open.retain(|socket| socket.take_error().is_ok() && socket.peer_addr().is_ok());
            open.extend([c, s]);
        }
        // A cut (or stop) that came while this connection was being made: it must not survive it.
        if shape.cut.load(Ordering::SeqCst) || shape.stopped.load(Ordering::SeqCst) {
            let _ = (client.shutdown(Shutdown::Both), server.shutdown(Shutdown::Both));
            continue;
        }
        for (from, to) in [(&client, &server), (&server, &client)] {
            if let (Ok(from), Ok(to)) = (from.try_clone(), to.try_clone()) {
                forward(from, to, shape.clone());
            }
        }
    }
}

/// One direction: a reader stamping chunks with their delivery time, a writer honouring it.
fn forward(mut from: TcpStream, mut to: TcpStream, shape: Arc<Shape>) {
    // Bounded: a slow reader holds the writer back, as TCP's window would.
    let (send, receive) = mpsc::sync_channel::<(Instant, Vec<u8>)>(256);
    let s = shape.clone();
    std::thread::spawn(move || {
        let mut buffer = vec![0u8; 64 * 1024];
        let mut last = Instant::now();
        // A small deterministic generator is enough for jitter.
        let mut state = 0x9e37_79b9_7f4a_7c15u64 ^ (from.local_addr().map_or(0, |a| a.port() as u64));
        loop {
            let n = match from.read(&mut buffer) {
                Ok(0) | Err(_) => break,
                Ok(n) => n,
            };
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let jitter = s.jitter_us.load(Ordering::Relaxed);
            let extra = if jitter > 0 { state % (jitter + 1) } else { 0 };
            let delay = Duration::from_micros(s.delay_us.load(Ordering::Relaxed) + extra);
            last = last.max(Instant::now() + delay);
            if send.send((last, buffer[..n].to_vec())).is_err() {
                break;
            }
        }
        let _ = from.shutdown(Shutdown::Both);
    });
    std::thread::spawn(move || {
        while let Ok((at, bytes)) = receive.recv() {
            let now = Instant::now();
            if at > now {
                std::thread::sleep(at - now);
            }
            if shape.cut.load(Ordering::SeqCst) || to.write_all(&bytes).is_err() {
                break;
            }
        }
        let _ = to.shutdown(Shutdown::Both);
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn echo_server() -> SocketAddr {
        let listener = TcpListener::bind("127.0.0.1:0").expect("bind");
        let address = listener.local_addr().expect("address");
        std::thread::spawn(move || {
            for stream in listener.incoming().flatten() {
                std::thread::spawn(move || {
                    let mut s = stream;
                    let mut buffer = [0u8; 1024];
                    while let Ok(n) = s.read(&mut buffer) {
                        if n == 0 || s.write_all(&buffer[..n]).is_err() {
                            break;
                        }
                    }
                });
            }
        });
        address
    }

    fn round_trip(address: SocketAddr) -> std::io::Result<Duration> {
        let mut s = TcpStream::connect(address)?;
        s.set_read_timeout(Some(Duration::from_secs(5)))?;
        let start = Instant::now();
        s.write_all(b"ping")?;
        let mut reply = [0u8; 4];
        s.read_exact(&mut reply)?;
        assert_eq!(&reply, b"ping");
        Ok(start.elapsed())
    }

    #[test]
    fn delays_each_direction_and_cuts_and_restores() {
        let proxy = LatencyProxy::start(echo_server(), Duration::from_millis(30)).expect("proxy");
        let rtt = round_trip(proxy.address()).expect("a round trip through the proxy");
        // Two one-way delays at least; an idle loopback does the rest in well under a second.
        assert!(rtt >= Duration::from_millis(60), "round trip {rtt:?}");
        proxy.set_delay(Duration::ZERO);
        // A connection open before the cut is cut too.
        let mut open = TcpStream::connect(proxy.address()).expect("connect");
        open.set_read_timeout(Some(Duration::from_secs(5))).expect("timeout");
        open.write_all(b"ping").expect("write");
        let mut reply = [0u8; 4];
        open.read_exact(&mut reply).expect("a reply before the cut");
        proxy.cut();
        let _ = open.write_all(b"ping");
        assert!(open.read_exact(&mut reply).is_err(), "a connection open before the cut must be cut");
        let mut s = TcpStream::connect(proxy.address()).expect("the listener still accepts");
        s.set_read_timeout(Some(Duration::from_secs(5))).expect("timeout");
        let _ = s.write_all(b"ping");
        let mut reply = [0u8; 4];
        assert!(s.read_exact(&mut reply).is_err(), "a cut proxy must not carry traffic");
        proxy.restore();
        round_trip(proxy.address()).expect("traffic flows again after restore");
    }
}
