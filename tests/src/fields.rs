//! Reading a generated message's fields back from its derived `Debug`, and a small seeded
//! generator: what the codec cross-checks (pymavlink, the `mavlink` crate) share to compare
//! every field of every cbfly message without a line of code per message.

/// splitmix64: a small seeded generator, so a cross-check's inputs are the same on every run.
#[derive(Debug, Clone)]
pub struct Rng(pub u64);

impl Rng {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// `n` random bytes.
    pub fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.next_u64() as u8).collect()
    }
}

/// A field's value as the Rust struct's `Debug` shows it.
#[derive(Debug, Clone, PartialEq)]
pub enum RustValue {
    /// A number.
    Scalar(String),
    /// An array of numbers.
    Array(Vec<String>),
}

impl RustValue {
    /// The scalar, or the array's items.
    pub fn items(&self) -> Vec<&str> {
        match self {
            RustValue::Scalar(s) => vec![s.as_str()],
            RustValue::Array(v) => v.iter().map(String::as_str).collect(),
        }
    }
}

/// The fields of a derived `Debug` of a flat struct (`Name { a: 1, b: [1.0, 2.0] }`), in
/// declaration order, which for the generated messages is wire order.
pub fn parse_debug(s: &str) -> Result<Vec<(String, RustValue)>, String> {
    let open = s.find(" { ").ok_or_else(|| format!("not a struct: {s}"))?;
    let mut rest = s[open + 3..]
        .strip_suffix(" }")
        .ok_or_else(|| format!("not a struct: {s}"))?;
    let mut fields = Vec::new();
    while !rest.is_empty() {
        let colon = rest
            .find(": ")
            .ok_or_else(|| format!("no field in {rest}"))?;
        let name = rest[..colon].trim().to_string();
        rest = &rest[colon + 2..];
        let (value, after) = if let Some(inner) = rest.strip_prefix('[') {
            let end = inner
                .find(']')
                .ok_or_else(|| format!("open array in {rest}"))?;
            let items = inner[..end]
                .split(", ")
                .filter(|x| !x.is_empty())
                .map(String::from)
                .collect();
            (RustValue::Array(items), &inner[end + 1..])
        } else {
            let end = rest.find(", ").unwrap_or(rest.len());
            (RustValue::Scalar(rest[..end].to_string()), &rest[end..])
        };
        rest = after.strip_prefix(", ").unwrap_or(after);
        fields.push((name, value));
    }
    Ok(fields)
}

/// Whether a `Debug` number is a float (Rust always prints `.`, an exponent, NaN or inf).
pub fn is_float_text(s: &str) -> bool {
    s.contains(['.', 'e', 'N', 'i'])
}

/// Whether any float field is NaN or infinite.
pub fn has_non_finite_float(fields: &[(String, RustValue)]) -> bool {
    fields.iter().any(|(_, v)| {
        v.items()
            .iter()
            .any(|x| is_float_text(x) && !x.parse::<f64>().is_ok_and(f64::is_finite))
    })
}

/// MAVLink's name of a Rust field (`type` is a keyword in Rust).
pub fn mavlink_name(rust: &str) -> &str {
    rust.strip_suffix('_').unwrap_or(rust)
}
