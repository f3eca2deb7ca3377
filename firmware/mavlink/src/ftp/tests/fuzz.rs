//! Random payloads: no panic, every response well formed, nothing outside touched.

use std::fs;

use super::*;
use crate::ftp::*;

/// xorshift64*: a fixed-seed generator, so a failure reproduces.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }

    fn byte(&mut self) -> u8 {
        self.next() as u8
    }
}

#[test]
fn random_payloads_never_panic_and_stay_in_the_root() {
    let tree = Tree::new();
    let mut server = tree.server(FtpLimits {
        max_file_bytes: 16 * 1024,
        max_sessions: 3,
    });
    fs::write(tree.root().join("seed.bin"), pattern(3000)).unwrap();
    const PATHS: [&[u8]; 10] = [
        b"a",
        b"/d",
        b"d/b\0",
        b"/seed.bin",
        b"seed.bin\0",
        b"/",
        b"../outside/secret",
        b"d/../../x",
        b"a\0d/e",
        b"/d\0/a\0",
    ];
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut previous = [0u8; PAYLOAD_LEN];
    for _ in 0..20_000 {
        let mut raw = [0u8; PAYLOAD_LEN];
        if rng.below(10) == 0 {
            raw = previous;
        } else {
            for b in raw.iter_mut() {
                *b = rng.byte();
            }
            raw[2] = rng.below(4) as u8;
            if rng.below(10) < 8 {
                raw[3] = rng.below(18) as u8;
                if raw[3] >= 16 {
                    raw[3] += 112; // 128, 129
                }
            }
            if rng.below(3) > 0 {
                raw[8..12].copy_from_slice(&(rng.below(4000) as u32).to_le_bytes());
            }
            match rng.below(3) {
                0 => {}
                1 => {
                    let path = PATHS[rng.below(PATHS.len() as u64) as usize];
                    raw[12..12 + path.len()].copy_from_slice(path);
                    raw[4] = path.len() as u8;
                }
                _ => raw[4] = rng.below(241) as u8,
            }
        }
        previous = raw;
        let header = RawHeader::read(&raw);
        let out = server.handle(&raw);
        assert!(out.len() <= BURST_PACKETS);
        for (i, r) in out.iter().enumerate() {
            let reply = Payload::decode(r).expect("responses always decode");
            assert_eq!(reply.seq, header.seq.wrapping_add(1 + i as u16));
            assert_eq!(reply.session, header.session);
            assert_eq!(reply.req_opcode, header.opcode);
            if reply.opcode == Opcode::Nak {
                reply.nak_info().unwrap();
            }
        }
        assert!(server.open_sessions() <= 3);
    }
    tree.assert_outside_untouched();
}
