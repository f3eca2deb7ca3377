//! An impaired UDP link: a bad radio between a ground station and the vehicle, or between
//! the companion and its flight controller, for the tests that must show a mission or a
//! transfer survives it.
//!
//! Datagrams from whoever last sent to the listening address go to `forward_to`, and
//! answers from there go back to that sender. Each direction loses, duplicates, delays
//! (jitter) and reorders datagrams as its [`Impairment`] says, decided by a seeded
//! generator over the datagram's index in its direction, so a run treats the same
//! traffic the same way every time.

use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::tap::{GapReport, StreamGaps};

/// What one direction of the link does to datagrams.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Impairment {
    /// Share lost (0..=1).
    pub loss: f64,
    /// Share of those passed that arrive twice.
    pub duplicate: f64,
    /// Share held back past the ones after them (by one extra `jitter`, at least 20 ms).
    pub reorder: f64,
    /// Each datagram is delayed by a uniform time in [0, jitter].
    pub jitter: Duration,
}

impl Impairment {
    /// Loss alone.
    pub fn loss(loss: f64) -> Self {
        Self {
            loss,
            ..Self::default()
        }
    }
}

/// Datagram counts of one direction.
#[derive(Debug, Default)]
pub struct DirectionCounts {
    /// Passed on (duplicates counted once).
    pub forwarded: AtomicU64,
    /// Dropped.
    pub dropped: AtomicU64,
    /// Sent twice.
    pub duplicated: AtomicU64,
    /// Held back past later ones.
    pub reordered: AtomicU64,
}

impl DirectionCounts {
    /// (forwarded, dropped) now.
    pub fn get(&self) -> (u64, u64) {
        (
            self.forwarded.load(Ordering::Relaxed),
            self.dropped.load(Ordering::Relaxed),
        )
    }

    /// (duplicated, reordered) now.
    pub fn disorder(&self) -> (u64, u64) {
        (
            self.duplicated.load(Ordering::Relaxed),
            self.reordered.load(Ordering::Relaxed),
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
    client: Arc<Mutex<Option<SocketAddr>>>,
    gaps: Arc<Mutex<StreamGaps>>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

/// Deterministic draws: SplitMix64 over (seed, direction, index, what).
#[derive(Debug, Clone, Copy)]
struct Draws {
    seed: u64,
}

impl Draws {
    fn mix(mut z: u64) -> u64 {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A uniform number in [0, 1) for draw `what` of the `index`th datagram of `direction`.
    fn uniform(&self, direction: u64, index: u64, what: u64) -> f64 {
        let bits = Self::mix(self.seed ^ Self::mix(direction ^ Self::mix(index ^ (what << 56))));
        // 53 bits as a uniform number in [0, 1).
        ((bits >> 11) as f64) / ((1u64 << 53) as f64)
    }

    /// Whether the `index`th datagram of `direction` is dropped at `fraction`.
    fn drops(&self, direction: u64, index: u64, fraction: f64) -> bool {
        self.uniform(direction, index, 0) < fraction
    }
}

/// What happens to one datagram: the delays of its copies (none: lost).
#[derive(Debug, Clone, PartialEq)]
struct Fate {
    delays: Vec<Duration>,
    reordered: bool,
}

fn fate(d: &Draws, imp: &Impairment, direction: u64, index: u64) -> Fate {
    if d.drops(direction, index, imp.loss) {
        return Fate {
            delays: Vec::new(),
            reordered: false,
        };
    }
    let jitter = |what| imp.jitter.mul_f64(d.uniform(direction, index, what));
    let reordered = d.uniform(direction, index, 1) < imp.reorder;
    let hold = if reordered {
        imp.jitter.max(Duration::from_millis(20))
    } else {
        Duration::ZERO
    };
    let mut delays = vec![jitter(2) + hold];
    if d.uniform(direction, index, 3) < imp.duplicate {
        delays.push(jitter(4) + hold);
    }
    Fate { delays, reordered }
}

/// Datagrams waiting for their time, earliest first.
type Queue = BinaryHeap<Reverse<(Instant, u64, Vec<u8>)>>;

/// One direction: receives on `rx`, applies `imp`, sends on `tx` to `to()`.
struct Direction {
    rx: UdpSocket,
    tx: UdpSocket,
    imp: Impairment,
    draws: Draws,
    id: u64,
    counts: Arc<ProxyCounts>,
    stop: Arc<AtomicBool>,
    /// Times what arrives (upstream: what the client sent), before any impairment.
    tap: Option<Arc<Mutex<StreamGaps>>>,
    started: Instant,
}

impl Direction {
    fn counts(&self) -> &DirectionCounts {
        if self.id == 0 {
            &self.counts.upstream
        } else {
            &self.counts.downstream
        }
    }

    /// Runs until stopped: `accept` says whether a datagram from `from` is this
    /// direction's (and may note the sender); `to` is where it goes.
    fn run(self, accept: impl Fn(SocketAddr) -> bool, to: impl Fn() -> Option<SocketAddr>) {
        let mut buf = vec![0u8; 65536];
        let mut index = 0u64;
        let mut queue = Queue::new();
        let mut order = 0u64;
        while !self.stop.load(Ordering::SeqCst) {
            if let Ok((n, from)) = self.rx.recv_from(&mut buf)
                && accept(from)
            {
                if let Some(Ok(mut t)) = self.tap.as_ref().map(|t| t.lock()) {
                    t.observe(self.started.elapsed(), &buf[..n]);
                }
                index += 1;
                let f = fate(&self.draws, &self.imp, self.id, index);
                let c = self.counts();
                if f.delays.is_empty() {
                    c.dropped.fetch_add(1, Ordering::Relaxed);
                } else {
                    // Counted first, so a peer that got it sees it counted.
                    c.forwarded.fetch_add(1, Ordering::Relaxed);
                    c.duplicated
                        .fetch_add(f.delays.len() as u64 - 1, Ordering::Relaxed);
                    c.reordered
                        .fetch_add(u64::from(f.reordered), Ordering::Relaxed);
                    let now = Instant::now();
                    for d in f.delays {
                        order += 1;
                        queue.push(Reverse((now + d, order, buf[..n].to_vec())));
                    }
                }
            }
            let now = Instant::now();
            while queue.peek().is_some_and(|Reverse((at, ..))| *at <= now) {
                let Some(Reverse((_, _, bytes))) = queue.pop() else {
                    break;
                };
                if let Some(to) = to() {
                    let _ = self.tx.send_to(&bytes, to);
                }
            }
        }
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
        let imp = Impairment::loss(drop_fraction.clamp(0.0, 1.0));
        Self::impaired(listen, forward_to, imp, imp, seed)
    }

    /// As [`Self::start`], with `up` applied from the client to `forward_to` and `down`
    /// on the way back.
    pub fn impaired(
        listen: SocketAddr,
        forward_to: SocketAddr,
        up: Impairment,
        down: Impairment,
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
        // A short timeout: the threads send delayed datagrams on time and notice the stop flag.
        for s in [&client_side, &server_side] {
            s.set_read_timeout(Some(Duration::from_millis(2)))?;
        }
        let listen = client_side.local_addr()?;
        let draws = Draws { seed };
        let counts = Arc::new(ProxyCounts::default());
        let stop = Arc::new(AtomicBool::new(false));
        let client: Arc<Mutex<Option<SocketAddr>>> = Arc::new(Mutex::new(None));
        let gaps = Arc::new(Mutex::new(StreamGaps::default()));
        let started = Instant::now();
        let direction = |rx: &UdpSocket, tx: &UdpSocket, imp, id| -> io::Result<Direction> {
            Ok(Direction {
                rx: rx.try_clone()?,
                tx: tx.try_clone()?,
                imp,
                draws,
                id,
                counts: counts.clone(),
                stop: stop.clone(),
                tap: (id == 0).then(|| gaps.clone()),
                started,
            })
        };
        let up = {
            let d = direction(&client_side, &server_side, up, 0)?;
            let client = client.clone();
            std::thread::spawn(move || {
                d.run(
                    |from| {
                        if let Ok(mut c) = client.lock() {
                            *c = Some(from);
                        }
                        true
                    },
                    || Some(forward_to),
                )
            })
        };
        let down = {
            let d = direction(&server_side, &client_side, down, 1)?;
            let client = client.clone();
            std::thread::spawn(move || {
                d.run(
                    |from| from == forward_to,
                    || client.lock().ok().and_then(|c| *c),
                )
            })
        };
        Ok(LossyProxy {
            listen,
            counts,
            client,
            gaps,
            stop,
            threads: vec![up, down],
        })
    }

    /// Where clients send.
    pub fn local_addr(&self) -> SocketAddr {
        self.listen
    }

    /// The client's address (the last sender to [`Self::local_addr`]), once it spoke.
    pub fn client(&self) -> Option<SocketAddr> {
        self.client.lock().ok().and_then(|c| *c)
    }

    /// The longest silences of the client's setpoints and heartbeats so far.
    pub fn gaps(&self) -> GapReport {
        self.gaps.lock().map(|g| g.report()).unwrap_or_default()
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
        let d = Draws { seed: 7 };
        let n = 20_000;
        let dropped = (0..n).filter(|&i| d.drops(0, i, 0.2)).count();
        assert!((3600..4400).contains(&dropped), "{dropped}");
        let again = (0..n).filter(|&i| d.drops(0, i, 0.2)).count();
        assert_eq!(dropped, again);
        let other_way: Vec<bool> = (0..64).map(|i| d.drops(1, i, 0.2)).collect();
        let this_way: Vec<bool> = (0..64).map(|i| d.drops(0, i, 0.2)).collect();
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

    #[test]
    fn fates_duplicate_delay_and_reorder_near_their_shares() {
        let d = Draws { seed: 11 };
        let imp = Impairment {
            loss: 0.2,
            duplicate: 0.05,
            reorder: 0.1,
            jitter: Duration::from_millis(50),
        };
        let fates: Vec<Fate> = (0..20_000).map(|i| fate(&d, &imp, 0, i)).collect();
        let lost = fates.iter().filter(|f| f.delays.is_empty()).count();
        let twice = fates.iter().filter(|f| f.delays.len() == 2).count();
        let held = fates.iter().filter(|f| f.reordered).count();
        assert!((3600..4400).contains(&lost), "{lost}");
        assert!((600..1000).contains(&twice), "{twice}");
        assert!((1400..1800).contains(&held), "{held}");
        let max = fates.iter().flat_map(|f| &f.delays).max().unwrap();
        assert!(
            *max <= Duration::from_millis(100) && *max >= Duration::from_millis(90),
            "{max:?}"
        );
    }
}
