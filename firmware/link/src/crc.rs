//! The MAVLink checksum: CRC-16/MCRF4XX (the "X.25" CRC of the MAVLink spec), seeded 0xFFFF,
//! accumulated over the frame from the length byte through the payload, then over the
//! message's CRC_EXTRA byte (which ties the checksum to the message's field layout).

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

    /// Adds every byte of `bytes`.
    pub fn add_all(mut self, bytes: &[u8]) -> Self {
        for &b in bytes {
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
}
