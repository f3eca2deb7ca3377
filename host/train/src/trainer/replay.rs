//! The ranker's replay: the latest labelled states in memory, and every one on disk in
//! an append-only file that each checkpoint covers up to a byte count.

use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::PathBuf;

use hestia_core::observation::CANDIDATES;
use hestia_core::rng::SplitMix64;

use super::{TrainError, io_err};
use crate::buffer::{CompactObs, Compactor};

/// One labelled state.
#[derive(Debug, Clone)]
pub(super) struct Labelled {
    pub(super) obs: CompactObs,
    /// True gain per real candidate.
    pub(super) gains: Vec<f32>,
}

/// A ring of the latest `cap` labelled states and the file behind it.
#[derive(Debug)]
pub(super) struct Replay {
    items: Vec<Labelled>,
    next: usize,
    cap: usize,
    path: PathBuf,
}

/// Counts the bytes read through it (a record's length is what its decoding consumed).
struct Counting<R> {
    inner: R,
    read: u64,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read += n as u64;
        Ok(n)
    }
}

impl Replay {
    /// The replay at `path`: with `covered = Some(bytes)` (a resume) the records of the
    /// file's first `bytes`, the rest cut off; else a new, empty file.
    pub(super) fn open(
        path: PathBuf,
        cap: usize,
        covered: Option<u64>,
        compactor: &mut Compactor,
    ) -> Result<Self, TrainError> {
        let mut replay = Self {
            items: Vec::new(),
            next: 0,
            cap: cap.max(1),
            path,
        };
        let Some(bytes) = covered else {
            std::fs::File::create(&replay.path).map_err(io_err(&replay.path))?;
            return Ok(replay);
        };
        let path = replay.path.clone();
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io_err(&path))?;
        f.set_len(bytes).map_err(io_err(&path))?;
        let mut r = Counting {
            inner: BufReader::new(f),
            read: 0,
        };
        while r.read < bytes {
            let s = decode(&mut r, compactor)
                .map_err(|e| TrainError::Checkpoint(format!("{}: {e}", path.display())))?;
            replay.push(s);
        }
        Ok(replay)
    }

    fn push(&mut self, s: Labelled) {
        if self.items.len() < self.cap {
            self.items.push(s);
        } else {
            self.items[self.next] = s;
        }
        self.next = (self.next + 1) % self.cap;
    }

    /// Appends `new` to the ring and the file; the bytes written.
    pub(super) fn append(&mut self, new: Vec<Labelled>) -> Result<u64, TrainError> {
        let path = self.path.clone();
        let f = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(io_err(&path))?;
        let mut w = BufWriter::new(f);
        let mut written = 0u64;
        for s in new {
            let record = encode(&s);
            w.write_all(&record).map_err(io_err(&path))?;
            written += record.len() as u64;
            self.push(s);
        }
        w.flush().map_err(io_err(&path))?;
        Ok(written)
    }

    /// States held.
    pub(super) fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether nothing is held.
    pub(super) fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// The states held, in ring order.
    pub(super) fn items(&self) -> &[Labelled] {
        &self.items
    }

    /// `n` states drawn uniformly with replacement (the replay must not be empty).
    pub(super) fn draw(&self, rng: &mut SplitMix64, n: usize) -> Vec<&Labelled> {
        (0..n)
            .map(|_| &self.items[rng.below(self.items.len() as u64) as usize])
            .collect()
    }
}

/// One record: the observation, then the gains' count and values (little-endian).
fn encode(s: &Labelled) -> Vec<u8> {
    let mut out = Vec::new();
    // Writing into a Vec cannot fail.
    let _ = s.obs.write(&mut out);
    out.extend_from_slice(&(s.gains.len() as u32).to_le_bytes());
    out.extend(s.gains.iter().flat_map(|g| g.to_le_bytes()));
    out
}

fn decode(r: &mut impl Read, compactor: &mut Compactor) -> io::Result<Labelled> {
    let obs = compactor.read(r)?;
    let mut b = [0u8; 4];
    r.read_exact(&mut b)?;
    let n = u32::from_le_bytes(b) as usize;
    if n > CANDIDATES {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("replay record: {n} gains, at most {CANDIDATES}"),
        ));
    }
    let mut v = vec![0u8; 4 * n];
    r.read_exact(&mut v)?;
    let gains = v
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok(Labelled { obs, gains })
}
