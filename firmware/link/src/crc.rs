//! The MAVLink checksum: CRC-16/MCRF4XX (the "X.25" CRC of the MAVLink spec), seeded 0xFFFF,
//! accumulated over the frame from the length byte through the payload, then over the
//! message's CRC_EXTRA byte (which ties the checksum to the message's field layout).
//!
//! [`Crc16::add`] is the byte-at-a-time shift-and-xor form of the MAVLink reference
//! implementation. [`Crc16::add_all`] computes the same CRC eight bytes at a time with
//! "slicing-by-8" tables (8 × 256 entries, 4 KiB of flash, built at compile time from `add`):
//! the CRC is linear over GF(2), so the effect of eight bytes on the 16-bit state is the xor of
//! eight independent table lookups instead of a chain of eight dependent byte steps. On the
//! host it is about four times faster over a frame; the per-tick frames make the CRC the
//! largest part of the firmware's link decode and encode (docs/benchmarks.md).

/// `TABLES[k][b]`: the state after feeding byte `b` and then `k` zero bytes into a zero state.
static TABLES: [[u16; 256]; 8] = build_tables();

const fn build_tables() -> [[u16; 256]; 8] {
    let mut t = [[0u16; 256]; 8];
    let mut b = 0;
    while b < 256 {
        t[0][b] = Crc16(0).add(b as u8).0;
        b += 1;
    }
    let mut k = 1;
    while k < 8 {
        let mut b = 0;
        while b < 256 {
            let prev = t[k - 1][b];
            t[k][b] = (prev >> 8) ^ t[0][(prev & 0xFF) as usize];
            b += 1;
        }
        k += 1;
    }
    t
}

/// A running MAVLink checksum.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Crc16(u16);

impl Default for Crc16 {
    fn default() -> Self {
        Self::new()
    }
}

impl Crc16 {
    /// The seed, 0xFFFF.
    pub const fn new() -> Self {
        Self(0xFFFF)
    }

    /// Adds one byte.
    pub const fn add(self, byte: u8) -> Self {
        let mut tmp = byte ^ (self.0 & 0xFF) as u8;
        tmp ^= tmp << 4;
        let t = tmp as u16;
        Self((self.0 >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4))
    }

    /// Adds every byte of `bytes` (eight at a time, then the rest one by one): the same
    /// value as [`add`](Self::add) byte by byte.
    pub fn add_all(mut self, bytes: &[u8]) -> Self {
        let t = &TABLES;
        let mut chunks = bytes.chunks_exact(8);
        for c in &mut chunks {
            let x = self.0 ^ u16::from_le_bytes([c[0], c[1]]);
            self.0 = t[7][(x & 0xFF) as usize]
                ^ t[6][(x >> 8) as usize]
                ^ t[5][c[2] as usize]
                ^ t[4][c[3] as usize]
                ^ t[3][c[4] as usize]
                ^ t[2][c[5] as usize]
                ^ t[1][c[6] as usize]
                ^ t[0][c[7] as usize];
        }
        for &b in chunks.remainder() {
            self = self.add(b);
        }
        self
    }

    /// The checksum so far.
    pub const fn value(self) -> u16 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::Crc16;

    #[test]
    fn check_value_of_crc16_mcrf4xx() {
        // The catalogue check value of CRC-16/MCRF4XX over "123456789" is 0x6F91.
        assert_eq!(Crc16::new().add_all(b"123456789").value(), 0x6F91);
    }

    #[test]
    fn sliced_crc_equals_the_byte_at_a_time_crc_at_every_length_and_seed() {
        // A fixed pseudo-random byte string (xorshift), every prefix length 0..=300 (all
        // remainders mod 8), from several running states.
        let mut x = 0x9E37_79B9u32;
        let bytes: [u8; 300] = core::array::from_fn(|_| {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            x as u8
        });
        for seed in [0xFFFFu16, 0x0000, 0x1234, 0xBEEF] {
            for n in 0..=bytes.len() {
                let slow = bytes[..n].iter().fold(Crc16(seed), |c, &b| c.add(b));
                assert_eq!(
                    Crc16(seed).add_all(&bytes[..n]),
                    slow,
                    "seed {seed:#x} n {n}"
                );
            }
        }
    }
}
