//! A lossy UDP proxy: a bad radio link between a ground station and the vehicle, for the
//! tests that must show a transfer survives loss.
//!
//! Datagrams from whoever last sent to the listening address go to `forward_to`, and
//! answers from there go back to that sender; each direction drops a fixed fraction,
//! decided by a seeded generator over the datagram's index in its direction, so a run
//! loses the same datagrams every time for the same traffic.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// Datagram counts of one direction.
#[derive(Debug, Default)]
pub struct DirectionCounts {
    /// Passed on.
    pub forwarded: AtomicU64,
    /// Dropped.
    pub dropped: AtomicU64,
}

impl DirectionCounts {
    /// (forwarded, dropped) now.
    pub fn get(&self) -> (u64, u64) {
        (
            self.forwarded.load(Ordering::Relaxed),
            self.dropped.load(Ordering::Relaxed),
        )
    }
}

/// Counts of both directions.
#[derive(Debug, Default)]
pub struct ProxyCounts {
    /// From the client (the listening side) to `forward_to`.
    pub upstream: DirectionCounts,
    /// From `forward_to` back to the client.
    pub downstream: DirectionCounts,
}

/// The running proxy; stops (and joins its threads) when dropped.
#[derive(Debug)]
pub struct LossyProxy {
    listen: SocketAddr,
    counts: Arc<ProxyCounts>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

/// Deterministic drops: SplitMix64 over (seed, direction, index).
#[derive(Debug, Clone, Copy)]
struct Dropper {
    seed: u64,
    fraction: f64,
}

impl Dropper {
    fn mix(mut z: u64) -> u64 {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Whether the `index`th datagram of `direction` is dropped.
    fn drops(&self, direction: u64, index: u64) -> bool {
        let bits = Self::mix(self.seed ^ Self::mix(direction ^ Self::mix(index)));
        // 53 bits as a uniform number in [0, 1).
        ((bits >> 11) as f64) / ((1u64 << 53) as f64) < self.fraction
    }
}

impl LossyProxy {
    /// Listens on `listen` (port 0: a free port), forwards to `forward_to`, dropping
    /// `drop_fraction` (0..=1) of the datagrams each way, chosen by `seed`.
    pub fn start(
        listen: SocketAddr,
        forward_to: SocketAddr,
        drop_fraction: f64,
        seed: u64,
    ) -> io::Result<LossyProxy> {
        let client_side = UdpSocket::bind(listen)?;
        let upstream_bind: SocketAddr = if forward_to.is_ipv4() {
            "127.0.0.1:0".parse()
        } else {
            "[::1]:0".parse()
        }
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
        let server_side = UdpSocket::bind(upstream_bind)?;
        // A short timeout so the threads notice the stop flag.
        for s in [&client_side, &server_side] {
            s.set_read_timeout(Some(Duration::from_millis(50)))?;
        }
        let listen = client_side.local_addr()?;
        let dropper = Dropper {
            seed,
            fraction: drop_fraction.clamp(0.0, 1.0),
        };
        let counts = Arc::new(ProxyCounts::default());
        let stop = Arc::new(AtomicBool::new(false));
        let client: Arc<Mutex<Option<SocketAddr>>> = Arc::new(Mutex::new(None));

        let up = {
            let (rx, tx) = (client_side.try_clone()?, server_side.try_clone()?);
            let (counts, stop, client) = (counts.clone(), stop.clone(), client.clone());
            std::thread::spawn(move || {
                let mut buf = vec![0u8; 65536];
                let mut index = 0u64;
                while !stop.load(Ordering::SeqCst) {
                    let Ok((n, from)) = rx.recv_from(&mut buf) else {
                        continue;
                    };
                    if let Ok(mut c) = client.lock() {
                        *c = Some(from);
                    }
                    index += 1;
                    if dropper.drops(0, index) {
                        counts.upstream.dropped.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    // Counted first, so a peer that got it sees it counted.
                    counts.upstream.forwarded.fetch_add(1, Ordering::Relaxed);
                    let _ = tx.send_to(&buf[..n], forward_to);
                }
            })
        };
        let down = {
            let (rx, tx) = (server_side, client_side);
            let (counts, stop) = (counts.clone(), stop.clone());
            std::thread::spawn(move || {
                let mut buf = vec![0u8; 65536];
                let mut index = 0u64;
                while !stop.load(Ordering::SeqCst) {
                    let Ok((n, from)) = rx.recv_from(&mut buf) else {
                        continue;
                    };
                    if from != forward_to {
                        continue;
                    }
                    let Some(to) = client.lock().ok().and_then(|c| *c) else {
                        continue;
                    };
                    index += 1;
                    if dropper.drops(1, index) {
                        counts.downstream.dropped.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    // Counted first, so a peer that got it sees it counted.
                    counts.downstream.forwarded.fetch_add(1, Ordering::Relaxed);
                    let _ = tx.send_to(&buf[..n], to);
                }
            })
        };
        Ok(LossyProxy {
            listen,
            counts,
            stop,
            threads: vec![up, down],
        })
    }

    /// Where clients send.
    pub fn local_addr(&self) -> SocketAddr {
        self.listen
    }

    /// The counts so far.
    pub fn counts(&self) -> &ProxyCounts {
        &self.counts
    }
}

impl Drop for LossyProxy {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drops_are_seeded_and_near_the_fraction() {
        let d = Dropper {
            seed: 7,
            fraction: 0.2,
        };
        let n = 20_000;
        let dropped = (0..n).filter(|&i| d.drops(0, i)).count();
        assert!((3600..4400).contains(&dropped), "{dropped}");
        let again = (0..n).filter(|&i| d.drops(0, i)).count();
        assert_eq!(dropped, again);
        let other_way: Vec<bool> = (0..64).map(|i| d.drops(1, i)).collect();
        let this_way: Vec<bool> = (0..64).map(|i| d.drops(0, i)).collect();
        assert_ne!(
            other_way, this_way,
            "the directions lose different datagrams"
        );
    }

    #[test]
    fn it_forwards_both_ways_and_counts() {
        let server = UdpSocket::bind("127.0.0.1:0").unwrap();
        server
            .set_read_timeout(Some(Duration::from_millis(500)))
            .unwrap();
        let proxy = LossyProxy::start(
            "127.0.0.1:0".parse().unwrap(),
            server.local_addr().unwrap(),
            0.0,
            1,
        )
        .unwrap();
        let client = UdpSocket::bind("127.0.0.1:0").unwrap();
        client
            .set_read_timeout(Some(Duration::from_millis(500)))
            .unwrap();
        client.send_to(b"ping", proxy.local_addr()).unwrap();
        let mut buf = [0u8; 16];
        let (n, via) = server.recv_from(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"ping");
        server.send_to(b"pong", via).unwrap();
        let n = client.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], b"pong");
        assert_eq!(proxy.counts().upstream.get(), (1, 0));
        assert_eq!(proxy.counts().downstream.get(), (1, 0));
    }
}
