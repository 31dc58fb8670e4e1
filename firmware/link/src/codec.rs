//! Little-endian payload encoding with MAVLink 2's rules: fields in wire order (the generated
//! [`crate::messages`] lists them so), trailing zero bytes truncated on encode (but at least one
//! byte is sent), and a short payload extended with zeros on decode. No allocation: the writer
//! fills a caller's fixed buffer, the reader reads a borrowed slice.

/// The largest payload MAVLink carries \[bytes\].
pub const MAX_PAYLOAD_LEN: usize = 255;

/// Writes a payload into a fixed buffer. Writes past the buffer are dropped (and make
/// [`PayloadWriter::overflowed`] true); the generated messages never exceed 255 bytes.
#[derive(Debug)]
pub struct PayloadWriter<'a> {
    buf: &'a mut [u8],
    len: usize,
    overflowed: bool,
}

macro_rules! put {
    ($($name:ident: $t:ty),*) => {$(
        #[doc = concat!("Appends a little-endian `", stringify!($t), "`.")]
        pub fn $name(&mut self, v: $t) {
            self.put(&v.to_le_bytes());
        }
    )*};
}

impl<'a> PayloadWriter<'a> {
    /// A writer at the start of `buf`.
    pub fn new(buf: &'a mut [u8]) -> Self {
        Self {
            buf,
            len: 0,
            overflowed: false,
        }
    }

    fn put(&mut self, bytes: &[u8]) {
        let end = self.len + bytes.len();
        if end > self.buf.len() {
            self.overflowed = true;
            return;
        }
        self.buf[self.len..end].copy_from_slice(bytes);
        self.len = end;
    }

    put!(u8: u8, i8: i8, u16: u16, i16: i16, u32: u32, i32: i32, u64: u64, i64: i64, f32: f32, f64: f64);

    /// Bytes written (before truncation).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing was written.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Whether a write did not fit.
    pub fn overflowed(&self) -> bool {
        self.overflowed
    }

    /// The MAVLink 2 wire length: trailing zeros dropped, at least 1 byte.
    pub fn truncated_len(&self) -> usize {
        let mut n = self.len;
        while n > 1 && self.buf[n - 1] == 0 {
            n -= 1;
        }
        n.max(1).min(self.len.max(1))
    }
}

/// Reads a payload; bytes past its end read as zero (MAVLink 2 truncation).
#[derive(Debug)]
pub struct PayloadReader<'a> {
    buf: &'a [u8],
    pos: usize,
}

macro_rules! get {
    ($($name:ident: $t:ty),*) => {$(
        #[doc = concat!("Reads a little-endian `", stringify!($t), "` (zeros past the end).")]
        pub fn $name(&mut self) -> $t {
            let mut b = [0u8; core::mem::size_of::<$t>()];
            self.get(&mut b);
            <$t>::from_le_bytes(b)
        }
    )*};
}

impl<'a> PayloadReader<'a> {
    /// A reader at the start of `buf`.
    pub fn new(buf: &'a [u8]) -> Self {
        Self { buf, pos: 0 }
    }

    fn get(&mut self, out: &mut [u8]) {
        for b in out.iter_mut() {
            *b = self.buf.get(self.pos).copied().unwrap_or(0);
            self.pos += 1;
        }
    }

    get!(u8: u8, i8: i8, u16: u16, i16: i16, u32: u32, i32: i32, u64: u64, i64: i64, f32: f32, f64: f64);
}
