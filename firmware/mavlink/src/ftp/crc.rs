//! The CRC32 that CalcFileCRC32 answers with, as the real servers compute it.
//!
//! It is not zlib's CRC32. PX4 (`crc32part` from NuttX, seeded 0) and ArduPilot
//! (`AP_Filesystem::crc32`: `crc_crc32(0, ...)`) run the reflected IEEE polynomial
//! 0xEDB88320 with an initial value of 0 and no final inversion, and mavros checks
//! downloads with the same function (`nuttx_crc32`). zlib starts from all ones and
//! inverts at the end; the two agree only on the empty input. A client comparing a
//! local file must use this function too, hence it is public.
//!
//! `crc32fast` computes zlib's variant; seeding it with all ones and inverting its
//! result gives this one (its state is stored inverted).

/// Incremental MAVLink FTP CRC32.
#[derive(Debug, Clone)]
pub struct FtpCrc32 {
    hasher: crc32fast::Hasher,
}

impl FtpCrc32 {
    /// A CRC of nothing (0).
    pub fn new() -> FtpCrc32 {
        FtpCrc32 {
            hasher: crc32fast::Hasher::new_with_initial(!0),
        }
    }

    /// Feeds bytes.
    pub fn update(&mut self, bytes: &[u8]) {
        self.hasher.update(bytes);
    }

    /// The CRC of everything fed.
    pub fn finish(self) -> u32 {
        !self.hasher.finalize()
    }
}

impl Default for FtpCrc32 {
    fn default() -> Self {
        FtpCrc32::new()
    }
}

/// The MAVLink FTP CRC32 of `bytes`.
pub fn ftp_crc32(bytes: &[u8]) -> u32 {
    let mut crc = FtpCrc32::new();
    crc.update(bytes);
    crc.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// NuttX's `crc32part` (and ArduPilot's `crc_crc32`), bit by bit.
    fn nuttx_crc32(bytes: &[u8]) -> u32 {
        let mut crc = 0u32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    (crc >> 1) ^ 0xEDB8_8320
                } else {
                    crc >> 1
                };
            }
        }
        crc
    }

    #[test]
    fn matches_the_nuttx_crc_px4_and_ardupilot_answer_with() {
        // The check value of this variant (zlib's would be 0xCBF43926).
        assert_eq!(ftp_crc32(b"123456789"), 0x2DFD_2D88);
        assert_ne!(ftp_crc32(b"123456789"), crc32fast::hash(b"123456789"));
        assert_eq!(ftp_crc32(b""), 0);
        let data: Vec<u8> = (0..5000u32).map(|i| (i * 7 + 3) as u8).collect();
        assert_eq!(ftp_crc32(&data), nuttx_crc32(&data));
    }

    #[test]
    fn incremental_updates_equal_one_shot() {
        let data: Vec<u8> = (0..1000u32).map(|i| (i ^ 0x5A) as u8).collect();
        let mut crc = FtpCrc32::new();
        for chunk in data.chunks(77) {
            crc.update(chunk);
        }
        assert_eq!(crc.finish(), ftp_crc32(&data));
    }
}
