//! MAVLink telemetry logs (`.tlog`), the format MAVProxy writes and pymavlink, MAVExplorer and
//! QGroundControl read: a plain concatenation of records, each an 8-byte **big-endian** Unix
//! timestamp in microseconds followed by one raw MAVLink frame exactly as on the wire (v1 or
//! v2, signed or not), with no file header and no padding (pymavlink `mavutil.mavlogfile`:
//! `struct.unpack('>Q', f.read(8))`, then the frame). [`TlogWriter`] appends records through a
//! buffered writer and allocates nothing per record; [`TlogReader`] walks a log back, finding
//! each frame's length from its header (v2 `0xFD`: 10 + len + 2, + 13 if `incompat_flags` bit 0
//! says signed; v1 `0xFE`: 6 + len + 2), without checking CRCs (that is the parser's job).
//! Decisions: the caller supplies the timestamp (the SITL bridge writes the wall-clock time
//! at which each frame was sent or received, from [`unix_time_us`]); a log
//! that ends inside a record is an `UnexpectedEof` error, a record that does not start with a
//! MAVLink start byte is `InvalidData` — the reader stops at the first error rather than guess
//! (pymavlink's robust mode resynchronises, which can invent messages from noise).

use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use cbfly_link::frame::{
    HEADER_LEN_V1, HEADER_LEN_V2, INCOMPAT_SIGNED, SIGNATURE_LEN, STX_V1, STX_V2,
};

/// Length of the timestamp before each frame \[bytes\].
pub const TIMESTAMP_LEN: usize = 8;

/// Microseconds since the Unix epoch of `t` (0 before the epoch).
pub fn unix_time_us(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_micros()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

/// Appends timestamped frames to a telemetry log.
#[derive(Debug)]
pub struct TlogWriter<W: Write = BufWriter<File>> {
    out: W,
    records: u64,
}

impl TlogWriter<BufWriter<File>> {
    /// Creates (or truncates) the log at `path`.
    pub fn create(path: impl AsRef<Path>) -> io::Result<Self> {
        Ok(Self::new(BufWriter::new(File::create(path)?)))
    }
}

impl<W: Write> TlogWriter<W> {
    /// A log written to `out` (buffer it: every record is two small writes).
    pub fn new(out: W) -> Self {
        Self { out, records: 0 }
    }

    /// Appends one record: `unix_time_us` big-endian, then `frame` as is.
    pub fn record(&mut self, unix_time_us: u64, frame: &[u8]) -> io::Result<()> {
        self.out.write_all(&unix_time_us.to_be_bytes())?;
        self.out.write_all(frame)?;
        self.records += 1;
        Ok(())
    }

    /// Records written so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Writes out what is buffered.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Flushes and returns the underlying writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.out.flush()?;
        Ok(self.out)
    }
}

/// One record of a telemetry log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlogRecord {
    /// The record's timestamp \[µs since the Unix epoch\].
    pub unix_time_us: u64,
    /// The raw MAVLink frame, start byte to CRC (and signature).
    pub frame: Vec<u8>,
}

/// Reads the records of a telemetry log in order.
#[derive(Debug)]
pub struct TlogReader<R: Read = BufReader<File>> {
    input: R,
    failed: bool,
}

impl TlogReader<BufReader<File>> {
    /// Opens the log at `path`.
    pub fn open(path: impl AsRef<Path>) -> io::Result<Self> {
        Ok(Self::new(BufReader::new(File::open(path)?)))
    }
}

/// Fills `buf`; `Ok(false)` if the input ended before its first byte.
fn read_exact_or_eof(r: &mut impl Read, buf: &mut [u8]) -> io::Result<bool> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) if got == 0 => return Ok(false),
            Ok(0) => {
                return Err(io::Error::new(
                    io::ErrorKind::UnexpectedEof,
                    "tlog ends inside a record",
                ))
            }
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(true)
}

/// The whole frame's length from its first bytes (at least the start byte and the next two).
fn frame_len(head: &[u8]) -> io::Result<usize> {
    match head[0] {
        STX_V2 => {
            let signed = head[2] & INCOMPAT_SIGNED != 0;
            Ok(HEADER_LEN_V2 + head[1] as usize + 2 + if signed { SIGNATURE_LEN } else { 0 })
        }
        STX_V1 => Ok(HEADER_LEN_V1 + head[1] as usize + 2),
        b => Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("tlog record does not start with a MAVLink start byte (0x{b:02X})"),
        )),
    }
}

impl<R: Read> TlogReader<R> {
    /// A reader over `input`.
    pub fn new(input: R) -> Self {
        Self {
            input,
            failed: false,
        }
    }

    fn next_record(&mut self) -> io::Result<Option<TlogRecord>> {
        let mut ts = [0u8; TIMESTAMP_LEN];
        if !read_exact_or_eof(&mut self.input, &mut ts)? {
            return Ok(None);
        }
        let truncated = |e: io::Error| {
            if e.kind() == io::ErrorKind::UnexpectedEof {
                io::Error::new(io::ErrorKind::UnexpectedEof, "tlog ends inside a frame")
            } else {
                e
            }
        };
        // Start byte, length, and (v2) incompat flags or (v1) sequence: enough for the length.
        let mut head = [0u8; 3];
        self.input.read_exact(&mut head).map_err(truncated)?;
        let len = frame_len(&head)?;
        let mut frame = vec![0u8; len];
        frame[..3].copy_from_slice(&head);
        self.input.read_exact(&mut frame[3..]).map_err(truncated)?;
        Ok(Some(TlogRecord {
            unix_time_us: u64::from_be_bytes(ts),
            frame,
        }))
    }
}

impl<R: Read> Iterator for TlogReader<R> {
    type Item = io::Result<TlogRecord>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let r = self.next_record().transpose();
        if matches!(r, Some(Err(_))) {
            self.failed = true;
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbfly_link::messages::{Heartbeat, Statustext};
    use cbfly_link::{encode, Header, MAX_FRAME_LEN};

    fn frame<M: cbfly_link::Message>(m: &M, seq: u8) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(
            Header {
                system_id: 1,
                component_id: 1,
                sequence: seq,
            },
            m,
            &mut buf,
        );
        buf[..n].to_vec()
    }

    fn sample_frames() -> Vec<Vec<u8>> {
        let hb = Heartbeat {
            custom_mode: 0x0102_0304,
            type_: 2,
            autopilot: 12,
            base_mode: 0x81,
            system_status: 4,
            mavlink_version: 3,
        };
        let mut text = Statustext::default();
        text.text[..5].copy_from_slice(b"hello");
        let mut signed = frame(&hb, 9);
        signed[2] |= INCOMPAT_SIGNED;
        signed.extend_from_slice(&[0xAA; SIGNATURE_LEN]);
        // A MAVLink 1 HEARTBEAT: 6-byte header, 9-byte payload, CRC.
        let mut v1 = vec![STX_V1, 9, 3, 1, 1, 0];
        v1.extend_from_slice(&[0; 9]);
        v1.extend_from_slice(&[0x12, 0x34]);
        vec![
            frame(&hb, 0),
            frame(&text, 1),
            frame(&Heartbeat::default(), 2),
            signed,
            v1,
        ]
    }

    #[test]
    fn records_round_trip_through_a_file() {
        let dir = std::env::temp_dir().join(format!("cbfly-tlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("round_trip.tlog");
        let frames = sample_frames();
        let t0 = 1_700_000_000_123_456u64;
        let mut w = TlogWriter::create(&path).unwrap();
        for (i, f) in frames.iter().enumerate() {
            w.record(t0 + 4000 * i as u64, f).unwrap();
        }
        assert_eq!(w.records(), frames.len() as u64);
        w.flush().unwrap();
        drop(w);
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(
            bytes.len(),
            frames
                .iter()
                .map(|f| TIMESTAMP_LEN + f.len())
                .sum::<usize>()
        );
        // Big-endian timestamp first, then the frame verbatim.
        assert_eq!(bytes[..8], t0.to_be_bytes());
        assert_eq!(bytes[8..8 + frames[0].len()], frames[0][..]);
        let back: Vec<TlogRecord> = TlogReader::open(&path)
            .unwrap()
            .collect::<io::Result<_>>()
            .unwrap();
        assert_eq!(back.len(), frames.len());
        for (i, (r, f)) in back.iter().zip(&frames).enumerate() {
            assert_eq!(r.unix_time_us, t0 + 4000 * i as u64);
            assert_eq!(&r.frame, f);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_reader_stops_at_a_cut_or_a_bad_record() {
        let frames = sample_frames();
        let mut w = TlogWriter::new(Vec::new());
        for f in &frames[..2] {
            w.record(7, f).unwrap();
        }
        let bytes = w.finish().unwrap();
        let whole = TIMESTAMP_LEN + frames[0].len();
        // Cut inside the second frame, inside the second timestamp, and right after the first.
        for (cut, complete) in [(bytes.len() - 1, 1), (whole + 3, 1), (whole, 1)] {
            let got: Vec<_> = TlogReader::new(&bytes[..cut]).collect();
            let ok = got.iter().filter(|r| r.is_ok()).count();
            assert_eq!(ok, complete, "cut at {cut}");
            let errs: Vec<_> = got.iter().filter_map(|r| r.as_ref().err()).collect();
            assert_eq!(errs.len(), usize::from(cut != whole), "cut at {cut}");
            for e in errs {
                assert_eq!(e.kind(), io::ErrorKind::UnexpectedEof);
            }
        }
        let mut bad = bytes.clone();
        bad[whole + TIMESTAMP_LEN] = 0x55;
        let got: Vec<_> = TlogReader::new(&bad[..]).collect();
        assert_eq!(got.len(), 2);
        assert_eq!(
            got[1].as_ref().unwrap_err().kind(),
            io::ErrorKind::InvalidData
        );
        assert_eq!(TlogReader::new(&[][..]).count(), 0);
    }

    #[test]
    fn unix_time_is_microseconds() {
        let t = UNIX_EPOCH + std::time::Duration::from_micros(1_234_567);
        assert_eq!(unix_time_us(t), 1_234_567);
        assert_eq!(
            unix_time_us(UNIX_EPOCH - std::time::Duration::from_secs(1)),
            0
        );
    }
}
