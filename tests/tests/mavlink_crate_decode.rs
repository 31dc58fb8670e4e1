//! The `mavlink` crate (0.21, ardupilotmega dialect, MAVLink 2 extensions on), the MAVLink
//! library Rust clients use, reads every message cbfly encodes, and cbfly reads what the crate
//! encodes.
//!
//! For every message in `cbfly_link::messages` (the `for_each_message!` list, so a message
//! added to the generator is covered with no change here): payloads of seeded random field
//! values (every enum field a value of its enum, since the crate refuses others; bitmask
//! fields any bits; floats finite), an all-zero one (a 1-byte payload on the wire) and one
//! whose last third is zero (truncated on the wire), are
//!
//! - **cbfly → crate**: decoded from bytes into the cbfly struct, encoded with
//!   `cbfly_link::encode`, read by `mavlink::MavlinkReader` (CRC checked with the crate's own
//!   CRC_EXTRA), and every field value the crate holds (enum variants and bitflags turned back
//!   into numbers through the MAVLink XML the crate was generated from) compared with the cbfly
//!   struct's, with the header; the crate then re-encodes the message byte for byte;
//! - **crate → cbfly**: built by the crate from the same payload, encoded with
//!   `mavlink::write_v2_msg`, parsed by `cbfly_link::FrameParser` and `Frame::decode`, and
//!   compared field by field the same way.
//!
//! Beyond that, the messages a client sends the firmware (COMMAND_LONG, SET_POSITION_TARGET_LOCAL_NED,
//! MISSION_ITEM_INT, PARAM_SET) are built as a client would, with the crate's typed API,
//! and read by cbfly.
//!
//! The XML comes from the `mavlink` crate's own package (found with `cargo metadata`).

use std::collections::{BTreeMap, HashMap, HashSet};
use std::fmt::Debug;
use std::path::{Path, PathBuf};
use std::process::Command;

use cbfly_link::codec::PayloadReader;
use cbfly_link::messages as cb;
use cbfly_link::{encode, for_each_message, FrameParser, Header, Message, MAX_FRAME_LEN};
use cbfly_tests::fields::{has_non_finite_float, mavlink_name, parse_debug, Rng};
use mavlink::dialects::ardupilotmega as apm;
use mavlink::{MavHeader, MavlinkVersion, Message as _};

/// Random payloads per message and direction (besides the all-zero and zero-tail ones).
const RANDOM_PER_MESSAGE: usize = 8;

// ---------------------------------------------------------------------------------------------
// The MAVLink XML, as much as the test needs: messages (fields, types, enums), enums (entries,
// bitmask).

#[derive(Debug, Clone)]
struct FieldDef {
    name: String,
    /// The base type (`uint8_t`, `float`, `char`, …).
    base: String,
    /// Array length, 0 for a scalar.
    len: usize,
    enum_name: Option<String>,
    display_bitmask: bool,
    extension: bool,
}

impl FieldDef {
    fn elem_size(&self) -> usize {
        match self.base.as_str() {
            "uint8_t" | "int8_t" | "char" | "uint8_t_mavlink_version" => 1,
            "uint16_t" | "int16_t" => 2,
            "uint32_t" | "int32_t" | "float" => 4,
            "uint64_t" | "int64_t" | "double" => 8,
            t => panic!("unknown MAVLink type {t}"),
        }
    }
}

#[derive(Debug, Clone)]
struct MsgDef {
    name: String,
    /// Declaration order.
    fields: Vec<FieldDef>,
}

impl MsgDef {
    /// Wire order: the base fields by element size, largest first (stable), then the
    /// extensions as declared.
    fn wire_fields(&self) -> Vec<&FieldDef> {
        let mut base: Vec<&FieldDef> = self.fields.iter().filter(|f| !f.extension).collect();
        base.sort_by_key(|f| std::cmp::Reverse(f.elem_size()));
        base.extend(self.fields.iter().filter(|f| f.extension));
        base
    }

    fn payload_len(&self) -> usize {
        self.fields
            .iter()
            .map(|f| f.elem_size() * f.len.max(1))
            .sum()
    }
}

#[derive(Debug, Default, Clone)]
struct EnumDef {
    bitmask: bool,
    entries: Vec<(String, u64)>,
}

#[derive(Debug, Default)]
struct Dialect {
    messages: HashMap<u32, MsgDef>,
    enums: HashMap<String, EnumDef>,
    entry_values: HashMap<String, u64>,
}

/// The tags of an XML document (`/name` for an end tag), with their attributes, and the text
/// after each.
fn xml_tags(xml: &str) -> Vec<(String, HashMap<String, String>, String)> {
    let mut out = Vec::new();
    let mut rest = xml;
    while let Some(lt) = rest.find('<') {
        rest = &rest[lt..];
        if let Some(r) = rest.strip_prefix("<!--") {
            rest = &r[r.find("-->").expect("closed comment") + 3..];
            continue;
        }
        let gt = rest.find('>').expect("closed tag");
        let tag = &rest[1..gt];
        rest = &rest[gt + 1..];
        if tag.starts_with('?') || tag.starts_with('!') {
            continue;
        }
        let tag = tag.strip_suffix('/').unwrap_or(tag);
        let name_end = tag.find(char::is_whitespace).unwrap_or(tag.len());
        let mut attrs = HashMap::new();
        let mut a = &tag[name_end..];
        while let Some(eq) = a.find("=\"") {
            let key = a[..eq].trim().to_string();
            let v = &a[eq + 2..];
            let end = v.find('"').expect("closed attribute");
            attrs.insert(key, v[..end].to_string());
            a = &v[end + 1..];
        }
        let text = &rest[..rest.find('<').unwrap_or(rest.len())];
        out.push((tag[..name_end].to_string(), attrs, text.trim().to_string()));
    }
    out
}

impl Dialect {
    fn load(dir: &Path, file: &str, seen: &mut HashSet<String>, d: &mut Dialect) {
        if !seen.insert(file.to_string()) {
            return;
        }
        let path = dir.join(file);
        let xml = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
        let mut in_enum: Option<String> = None;
        let mut in_msg: Option<(u32, MsgDef)> = None;
        let mut extension = false;
        let mut last_value: Option<u64> = None;
        for (tag, attrs, text) in xml_tags(&xml) {
            match tag.as_str() {
                "include" => Self::load(dir, &text, seen, d),
                "enum" => {
                    let name = attrs["name"].clone();
                    let e = d.enums.entry(name.clone()).or_default();
                    e.bitmask |= attrs.get("bitmask").is_some_and(|b| b == "true");
                    in_enum = Some(name);
                    last_value = None;
                }
                "/enum" => in_enum = None,
                "entry" => {
                    let e = in_enum.as_ref().expect("entry inside an enum");
                    let value = match attrs.get("value") {
                        Some(v) => v.parse().expect("decimal entry value"),
                        None => last_value.map_or(0, |v| v + 1),
                    };
                    last_value = Some(value);
                    let name = attrs["name"].clone();
                    d.entry_values.insert(name.clone(), value);
                    d.enums.get_mut(e).unwrap().entries.push((name, value));
                }
                "message" => {
                    let id = attrs["id"].parse().expect("message id");
                    let name = attrs["name"].clone();
                    in_msg = Some((
                        id,
                        MsgDef {
                            name,
                            fields: Vec::new(),
                        },
                    ));
                    extension = false;
                }
                "extensions" => extension = true,
                "field" => {
                    let (_, m) = in_msg.as_mut().expect("field inside a message");
                    let t = &attrs["type"];
                    let (base, len) = match t.find('[') {
                        Some(i) => (
                            t[..i].to_string(),
                            t[i + 1..t.len() - 1].parse().expect("array length"),
                        ),
                        None => (t.clone(), 0),
                    };
                    m.fields.push(FieldDef {
                        name: attrs["name"].clone(),
                        base,
                        len,
                        enum_name: attrs.get("enum").cloned(),
                        display_bitmask: attrs.get("display").is_some_and(|v| v == "bitmask"),
                        extension,
                    });
                }
                "/message" => {
                    let (id, m) = in_msg.take().expect("message open");
                    d.messages.insert(id, m);
                }
                _ => {}
            }
        }
    }

    /// The ardupilotmega dialect (and what it includes) from the `mavlink` crate's package.
    fn ardupilotmega() -> Dialect {
        let dir = mavlink_crate_dir().join("mavlink/message_definitions/v1.0");
        let mut d = Dialect::default();
        Self::load(&dir, "ardupilotmega.xml", &mut HashSet::new(), &mut d);
        // As the crate's generator does: an enum a field shows as a bitmask is a bitmask.
        let shown: Vec<String> = d
            .messages
            .values()
            .flat_map(|m| &m.fields)
            .filter(|f| f.display_bitmask)
            .filter_map(|f| f.enum_name.clone())
            .collect();
        for e in shown {
            if let Some(e) = d.enums.get_mut(&e) {
                e.bitmask = true;
            }
        }
        d
    }

    /// Whether the crate decodes this field through `FromPrimitive` (an unknown value is an
    /// error), rather than as a number or bitflags.
    fn strict_enum(&self, f: &FieldDef) -> Option<&EnumDef> {
        let e = self.enums.get(f.enum_name.as_ref()?)?;
        (f.len == 0 && !e.bitmask && !f.display_bitmask).then_some(e)
    }
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// The host's target triple, as `rustc -vV` names it.
fn host_triple() -> String {
    let out = Command::new("rustc")
        .arg("-vV")
        .output()
        .expect("rustc -vV runs");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("host: "))
        .expect("rustc -vV names the host")
        .to_string()
}

/// The `mavlink` package's directory, from `cargo metadata`.
fn mavlink_crate_dir() -> PathBuf {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--offline",
            // Only the host's dependencies: a fresh machine's cache holds no Windows-only
            // crates (anstyle-wincon), which an unfiltered `--offline` metadata would need.
            "--filter-platform",
            &host_triple(),
            "--manifest-path",
        ])
        .arg(workspace_root().join("Cargo.toml"))
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("metadata JSON");
    let pkg = meta["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .find(|p| p["name"] == "mavlink")
        .expect("the mavlink package is a dependency");
    Path::new(pkg["manifest_path"].as_str().expect("manifest path"))
        .parent()
        .expect("package dir")
        .to_path_buf()
}

// ---------------------------------------------------------------------------------------------
// Payloads.

#[derive(Clone, Copy, PartialEq, Debug)]
enum Fill {
    Random,
    Zero,
    /// Random, the fields in the last third of the payload zero.
    ZeroTail,
}

/// A payload of `m` (full length) in wire order.
fn payload(m: &MsgDef, d: &Dialect, rng: &mut Rng, fill: Fill) -> Vec<u8> {
    let n = m.payload_len();
    let mut out = Vec::with_capacity(n);
    for f in m.wire_fields() {
        let size = f.elem_size();
        for _ in 0..f.len.max(1) {
            let zero = fill == Fill::Zero || (fill == Fill::ZeroTail && out.len() * 3 >= n * 2);
            if let Some(e) = d.strict_enum(f) {
                let max = if size == 8 {
                    u64::MAX
                } else {
                    (1u64 << (8 * size)) - 1
                };
                let valid: Vec<u64> = e
                    .entries
                    .iter()
                    .map(|&(_, v)| v)
                    .filter(|&v| v <= max)
                    .collect();
                assert!(!valid.is_empty(), "{}.{}: no value fits", m.name, f.name);
                let v = if zero {
                    *valid.iter().min().unwrap()
                } else {
                    valid[(rng.next_u64() % valid.len() as u64) as usize]
                };
                out.extend_from_slice(&v.to_le_bytes()[..size]);
            } else if zero {
                out.extend(std::iter::repeat_n(0, size));
            } else if f.base == "float" {
                let v = loop {
                    let v = f32::from_bits(rng.next_u64() as u32);
                    if v.is_finite() {
                        break v;
                    }
                };
                out.extend_from_slice(&v.to_le_bytes());
            } else if f.base == "double" {
                let v = loop {
                    let v = f64::from_bits(rng.next_u64());
                    if v.is_finite() {
                        break v;
                    }
                };
                out.extend_from_slice(&v.to_le_bytes());
            } else {
                out.extend(rng.bytes(size));
            }
        }
    }
    assert_eq!(out.len(), n);
    out
}

// ---------------------------------------------------------------------------------------------
// Field values, normalised to text: integers in decimal (enums and bitflags as their numbers),
// floats as Rust's `Debug` prints them (exact: shortest round trip), arrays item by item.

type Values = BTreeMap<String, Vec<String>>;

/// The cbfly struct's fields under their MAVLink names.
fn cbfly_values<M: Debug>(m: &M) -> Result<Values, String> {
    Ok(parse_debug(&format!("{m:?}"))?
        .into_iter()
        .map(|(n, v)| {
            (
                mavlink_name(&n).to_string(),
                v.items().into_iter().map(String::from).collect(),
            )
        })
        .collect())
}

/// Splits at `sep` where no bracket is open.
fn split_top<'a>(s: &'a str, sep: &str) -> Vec<&'a str> {
    let mut out = Vec::new();
    let (mut depth, mut start, mut i) = (0i32, 0, 0);
    let b = s.as_bytes();
    while i < s.len() {
        match b[i] {
            b'(' | b'[' | b'{' => depth += 1,
            b')' | b']' | b'}' => depth -= 1,
            _ => {}
        }
        if depth == 0 && s[i..].starts_with(sep) {
            out.push(&s[start..i]);
            i += sep.len();
            start = i;
            continue;
        }
        i += 1;
    }
    if start < s.len() {
        out.push(&s[start..]);
    }
    out
}

/// The inside of `Name { … }` as (field, value text) pairs.
fn struct_fields(s: &str) -> Result<Vec<(&str, &str)>, String> {
    let open = s.find(" { ").ok_or_else(|| format!("not a struct: {s}"))?;
    let inner = s[open + 3..]
        .strip_suffix(" }")
        .ok_or_else(|| format!("not a struct: {s}"))?;
    split_top(inner, ", ")
        .into_iter()
        .map(|f| {
            f.split_once(": ")
                .ok_or_else(|| format!("not a field: {f}"))
        })
        .collect()
}

/// One value of the crate's `Debug` as numbers.
fn crate_value(v: &str, d: &Dialect) -> Result<Vec<String>, String> {
    let v = v.trim();
    if let Some(inner) = v.strip_prefix('[').and_then(|x| x.strip_suffix(']')) {
        return split_top(inner, ", ")
            .into_iter()
            .map(|x| crate_value(x, d).map(|mut x| x.remove(0)))
            .collect();
    }
    if v.starts_with("CharArray {") {
        let data = struct_fields(v)?
            .into_iter()
            .find(|(k, _)| *k == "data")
            .ok_or_else(|| format!("no data in {v}"))?;
        return crate_value(data.1, d);
    }
    let first = v.chars().next().ok_or("empty value")?;
    if first.is_ascii_uppercase() && v != "NaN" {
        // Bitflags, `Name(A | B | 0x4)`, or an enum variant, `NAME`.
        if let Some(open) = v.find('(') {
            let inner = v[open + 1..]
                .strip_suffix(')')
                .ok_or_else(|| format!("bitflags {v}"))?;
            let mut bits = 0u64;
            for part in inner.split(" | ") {
                bits |= match part.strip_prefix("0x") {
                    Some(hex) => u64::from_str_radix(hex, 16).map_err(|e| format!("{v}: {e}"))?,
                    None => *d
                        .entry_values
                        .get(part)
                        .ok_or_else(|| format!("unknown flag {part} in {v}"))?,
                };
            }
            return Ok(vec![bits.to_string()]);
        }
        return d
            .entry_values
            .get(v)
            .map(|x| vec![x.to_string()])
            .ok_or_else(|| format!("unknown enum entry {v}"));
    }
    Ok(vec![v.to_string()])
}

/// The crate message's fields under their MAVLink names (`mavtype` is `type`).
fn crate_values(m: &apm::MavMessage, d: &Dialect) -> Result<Values, String> {
    let debug = format!("{m:?}");
    let inner = debug
        .split_once('(')
        .and_then(|(_, x)| x.strip_suffix(')'))
        .ok_or_else(|| format!("not a MavMessage variant: {debug}"))?;
    struct_fields(inner)?
        .into_iter()
        .map(|(k, v)| {
            let k = if k == "mavtype" { "type" } else { k };
            Ok((k.to_string(), crate_value(v, d)?))
        })
        .collect()
}

/// Compares the two sides and the XML's field list. The crate's definitions may be newer than
/// the ones cbfly was generated from: extension fields cbfly does not have (`extra`) are not
/// compared, but must read as zero in the crate when cbfly sent the frame
/// (`extras_zero`), as MAVLink 2's zero extension of a short payload says.
fn compare(
    ctx: &str,
    def: &MsgDef,
    extra: &[String],
    ours: &Values,
    theirs: &Values,
    extras_zero: bool,
    errs: &mut Vec<String>,
) {
    let xml: Vec<&str> = def.fields.iter().map(|f| f.name.as_str()).collect();
    let mut sorted = xml.clone();
    sorted.sort_unstable();
    let mut common: Vec<&str> = sorted
        .iter()
        .copied()
        .filter(|n| !extra.iter().any(|e| e == n))
        .collect();
    common.sort_unstable();
    let keys = |v: &Values| v.keys().cloned().collect::<Vec<_>>().join(",");
    if keys(ours) != common.join(",") || keys(theirs) != sorted.join(",") {
        errs.push(format!(
            "{ctx}: fields: XML {sorted:?} (cbfly lacks {extra:?}), cbfly {}, crate {}",
            keys(ours),
            keys(theirs)
        ));
        return;
    }
    for name in xml {
        if extra.iter().any(|e| e == name) {
            if extras_zero && theirs[name].iter().any(|v| v != "0" && v != "0.0") {
                errs.push(format!(
                    "{ctx}: {name} (an extension cbfly lacks): the crate reads {:?}, not 0",
                    theirs[name]
                ));
            }
        } else if ours[name] != theirs[name] {
            errs.push(format!(
                "{ctx}: {name}: cbfly {:?} vs mavlink crate {:?}",
                ours[name], theirs[name]
            ));
        }
    }
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

// ---------------------------------------------------------------------------------------------
// Both directions for one message type.

struct Check<'a> {
    d: &'a Dialect,
    errs: Vec<String>,
    /// Extension fields the crate's (newer) definitions have and cbfly does not.
    newer: Vec<String>,
    frames: usize,
    seq: u8,
}

impl Check<'_> {
    fn next_header(&mut self) -> Header {
        self.seq = self.seq.wrapping_add(1);
        let i = usize::from(self.seq) + self.frames;
        Header {
            system_id: (i * 7 % 250) as u8 + 1,
            component_id: (i * 13 % 250) as u8 + 1,
            sequence: self.seq,
        }
    }

    fn message<M: Message + Debug + Copy>(&mut self) {
        let Some(def) = self.d.messages.get(&M::ID).cloned() else {
            self.errs
                .push(format!("{} (#{}) is not in the XML", M::NAME, M::ID));
            return;
        };
        // The extension fields of the crate's definitions past cbfly's payload.
        let mut len = 0;
        let mut extra = Vec::new();
        for f in def.wire_fields() {
            if len >= M::PAYLOAD_LEN {
                extra.push(f);
            }
            len += f.elem_size() * f.len.max(1);
        }
        if !extra.iter().all(|f| f.extension) {
            self.errs.push(format!(
                "{}: cbfly's {}-byte payload ends before base fields {:?}",
                M::NAME,
                M::PAYLOAD_LEN,
                extra.iter().map(|f| &f.name).collect::<Vec<_>>()
            ));
            return;
        }
        let extra: Vec<String> = extra.iter().map(|f| f.name.clone()).collect();
        if !extra.is_empty() {
            self.newer
                .push(format!("{}: {}", M::NAME, extra.join(", ")));
        }
        if def.name != M::NAME
            || def.payload_len()
                != M::PAYLOAD_LEN
                    + def
                        .fields
                        .iter()
                        .filter(|f| extra.contains(&f.name))
                        .map(|f| f.elem_size() * f.len.max(1))
                        .sum::<usize>()
            || apm::MavMessage::extra_crc(M::ID) != M::CRC_EXTRA
        {
            self.errs.push(format!(
                "{}: name/length/CRC_EXTRA {}/{}/{} vs the crate's {}/{}/{}",
                M::NAME,
                M::NAME,
                M::PAYLOAD_LEN,
                M::CRC_EXTRA,
                def.name,
                def.payload_len(),
                apm::MavMessage::extra_crc(M::ID)
            ));
            return;
        }
        // cbfly's field order (its Debug) is the wire order the XML gives.
        let wire: Vec<&str> = def
            .wire_fields()
            .iter()
            .map(|f| f.name.as_str())
            .filter(|n| !extra.iter().any(|e| e == n))
            .collect();
        let ours: Vec<String> = parse_debug(&format!(
            "{:?}",
            M::read_payload(&mut PayloadReader::new(&[]))
        ))
        .expect("debug parses")
        .into_iter()
        .map(|(n, _)| mavlink_name(&n).to_string())
        .collect();
        if ours != wire {
            self.errs.push(format!(
                "{}: cbfly wire order {ours:?} vs XML {wire:?}",
                M::NAME
            ));
        }
        let mut rng = Rng(0xCBF1_C8A7_E000_0000 ^ u64::from(M::ID));
        let mut fills = vec![Fill::Zero, Fill::ZeroTail];
        fills.extend(std::iter::repeat_n(Fill::Random, RANDOM_PER_MESSAGE));
        for (k, fill) in fills.into_iter().enumerate() {
            let bytes = payload(&def, self.d, &mut rng, fill);
            let ctx = format!("{} {fill:?} #{k}", M::NAME);
            self.cbfly_to_crate::<M>(&def, &extra, &bytes, &ctx);
            self.crate_to_cbfly::<M>(&def, &extra, &bytes, &ctx);
        }
    }

    /// cbfly encodes, the crate decodes (and re-encodes).
    fn cbfly_to_crate<M: Message + Debug>(
        &mut self,
        def: &MsgDef,
        extra: &[String],
        bytes: &[u8],
        ctx: &str,
    ) {
        let msg = M::read_payload(&mut PayloadReader::new(bytes));
        let ours = cbfly_values(&msg).expect("cbfly debug parses");
        assert!(!has_non_finite_float(
            &parse_debug(&format!("{msg:?}")).unwrap()
        ));
        let header = self.next_header();
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(header, &msg, &mut buf);
        self.frames += 1;
        let ctx = format!("cbfly→crate {ctx} [{}]", hex(&buf[..n]));
        let mut reader = mavlink::MavlinkReader::new(&buf[..n]);
        let (h, m) = match reader.read_message::<apm::MavMessage>(MavlinkVersion::V2) {
            Ok(x) => x,
            Err(e) => {
                self.errs
                    .push(format!("{ctx}: the crate does not read it: {e:?}"));
                return;
            }
        };
        if (h.system_id, h.component_id, h.sequence)
            != (
                u32::from(header.system_id),
                header.component_id,
                header.sequence,
            )
            || m.message_id() != M::ID
            || m.message_name() != M::NAME
        {
            self.errs.push(format!(
                "{ctx}: header/id: crate {h:?} {} #{}",
                m.message_name(),
                m.message_id()
            ));
        }
        match crate_values(&m, self.d) {
            Ok(theirs) => compare(&ctx, def, extra, &ours, &theirs, true, &mut self.errs),
            Err(e) => self.errs.push(format!("{ctx}: {e}")),
        }
        let mut again = Vec::new();
        mavlink::write_v2_msg(&mut again, h, &m).expect("crate encodes");
        if again != buf[..n] {
            self.errs
                .push(format!("{ctx}: the crate re-encodes it as {}", hex(&again)));
        }
    }

    /// The crate encodes, cbfly parses and decodes.
    fn crate_to_cbfly<M: Message + Debug + Copy>(
        &mut self,
        def: &MsgDef,
        extra: &[String],
        bytes: &[u8],
        ctx: &str,
    ) {
        let ctx = format!("crate→cbfly {ctx}");
        let m = match apm::MavMessage::parse(MavlinkVersion::V2, M::ID, bytes) {
            Ok(m) => m,
            Err(e) => {
                self.errs.push(format!(
                    "{ctx}: the crate refuses the payload {}: {e:?}",
                    hex(bytes)
                ));
                return;
            }
        };
        let header = self.next_header();
        self.crate_frame::<M>(def, extra, &m, header, &ctx);
    }

    /// Sends the crate's `m` through cbfly's parser and compares.
    fn crate_frame<M: Message + Debug + Copy>(
        &mut self,
        def: &MsgDef,
        extra: &[String],
        m: &apm::MavMessage,
        header: Header,
        ctx: &str,
    ) -> Option<M> {
        let mut wire = Vec::new();
        let h = MavHeader {
            system_id: u32::from(header.system_id),
            component_id: header.component_id,
            sequence: header.sequence,
        };
        mavlink::write_v2_msg(&mut wire, h, m).expect("crate encodes");
        self.frames += 1;
        let ctx = format!("{ctx} [{}]", hex(&wire));
        let mut parser = FrameParser::new();
        let mut got = Vec::new();
        parser.push(&wire, |f| {
            got.push((f.version, f.header, f.message_id, f.decode::<M>()))
        });
        parser.end_of_datagram(|f| got.push((f.version, f.header, f.message_id, f.decode::<M>())));
        let stats = parser.stats();
        match got.as_slice() {
            [(2, hh, id, Some(ours))] if *hh == header && *id == M::ID && stats.errors() == 0 => {
                let ours_v = cbfly_values(ours).expect("cbfly debug parses");
                match crate_values(m, self.d) {
                    Ok(theirs) => {
                        compare(&ctx, def, extra, &ours_v, &theirs, false, &mut self.errs)
                    }
                    Err(e) => self.errs.push(format!("{ctx}: {e}")),
                }
                Some(*ours)
            }
            _ => {
                self.errs.push(format!(
                    "{ctx}: cbfly parsed {:?} (stats {stats:?})",
                    got.iter().map(|g| (g.0, g.1, g.2)).collect::<Vec<_>>()
                ));
                None
            }
        }
    }
}

#[test]
fn the_mavlink_crate_and_cbfly_read_each_others_messages() {
    let d = Dialect::ardupilotmega();
    let mut check = Check {
        d: &d,
        errs: Vec::new(),
        newer: Vec::new(),
        frames: 0,
        seq: 0,
    };
    let mut kinds = 0;
    macro_rules! each {
        ($t:ty) => {
            kinds += 1;
            check.message::<$t>();
        };
    }
    for_each_message!(each);
    assert_eq!(
        kinds,
        cb::KNOWN.len(),
        "for_each_message! lists every known message"
    );
    // Not a failure (extensions are optional on the wire), but worth knowing.
    for n in &check.newer {
        eprintln!("the mavlink crate's definitions have extensions cbfly lacks: {n}");
    }
    assert!(
        check.errs.is_empty(),
        "{} mismatches between the mavlink crate and cbfly over {} frames:\n{}",
        check.errs.len(),
        check.frames,
        check
            .errs
            .iter()
            .take(40)
            .cloned()
            .collect::<Vec<_>>()
            .join("\n")
    );
}

/// What a client built with the crate's typed API sends the firmware reaches it intact.
#[test]
fn a_clients_typed_messages_reach_cbfly_intact() {
    let d = Dialect::ardupilotmega();
    let mut check = Check {
        d: &d,
        errs: Vec::new(),
        newer: Vec::new(),
        frames: 0,
        seq: 0,
    };
    let header = Header {
        system_id: 245,
        component_id: 190,
        sequence: 7,
    };
    let def = |id: u32| d.messages[&id].clone();

    let arm = apm::MavMessage::COMMAND_LONG(apm::COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 1,
        command: apm::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        confirmation: 0,
        param1: 1.0,
        param2: 0.0,
        param3: f32::NAN,
        param4: -0.0,
        param5: 1e-38,
        param6: f32::MAX,
        param7: 47.397_742,
    });
    let c: cb::CommandLong = check
        .crate_frame(
            &def(cb::CommandLong::ID),
            &[],
            &arm,
            header,
            "COMMAND_LONG arm",
        )
        .expect("decoded");
    assert_eq!((c.command, c.param1, c.target_system), (400, 1.0, 1));
    assert!(c.param3.is_nan());
    assert!(c.param4.is_sign_negative());

    let sp =
        apm::MavMessage::SET_POSITION_TARGET_LOCAL_NED(apm::SET_POSITION_TARGET_LOCAL_NED_DATA {
            time_boot_ms: 123_456,
            target_system: 1,
            target_component: 1,
            coordinate_frame: apm::MavFrame::MAV_FRAME_LOCAL_NED,
            type_mask: apm::PositionTargetTypemask::from_bits_retain(2552),
            x: 12.5,
            y: -3.25,
            z: -2.5,
            vx: f32::NAN,
            vy: 0.0,
            vz: 0.0,
            afx: 0.0,
            afy: 0.0,
            afz: 0.0,
            yaw: 1.5,
            yaw_rate: 0.0,
        });
    let s: cb::SetPositionTargetLocalNed = check
        .crate_frame(
            &def(cb::SetPositionTargetLocalNed::ID),
            &[],
            &sp,
            header,
            "SET_POSITION_TARGET_LOCAL_NED",
        )
        .expect("decoded");
    assert_eq!(
        (s.coordinate_frame, s.type_mask, s.x, s.z),
        (1, 2552, 12.5, -2.5)
    );

    let item = apm::MavMessage::MISSION_ITEM_INT(apm::MISSION_ITEM_INT_DATA {
        target_system: 1,
        target_component: 1,
        seq: 0,
        frame: apm::MavFrame::MAV_FRAME_GLOBAL,
        command: apm::MavCmd::MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
        current: 0,
        autocontinue: 1,
        param1: 3.0,
        param2: 0.0,
        param3: 0.0,
        param4: 0.0,
        x: 473_977_420,
        y: 85_455_940,
        z: 0.0,
        mission_type: apm::MavMissionType::MAV_MISSION_TYPE_FENCE,
    });
    let i: cb::MissionItemInt = check
        .crate_frame(
            &def(cb::MissionItemInt::ID),
            &[],
            &item,
            header,
            "MISSION_ITEM_INT fence",
        )
        .expect("decoded");
    assert_eq!(
        (i.command, i.param1, i.x, i.y, i.mission_type, i.frame),
        (5004, 3.0, 473_977_420, 85_455_940, 1, 0)
    );

    let mut id = [0u8; 16];
    id[..15].copy_from_slice(b"MIS_TAKEOFF_ALT");
    let set = apm::MavMessage::PARAM_SET(apm::PARAM_SET_DATA {
        param_value: 3.0,
        target_system: 1,
        target_component: 1,
        param_id: id.into(),
        param_type: apm::MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    let p: cb::ParamSet = check
        .crate_frame(&def(cb::ParamSet::ID), &[], &set, header, "PARAM_SET")
        .expect("decoded");
    assert_eq!((p.param_value, p.param_id, p.param_type), (3.0, id, 9));

    assert!(check.errs.is_empty(), "{}", check.errs.join("\n"));
}

#[test]
fn the_crate_debug_reader_reads_enums_bitflags_and_char_arrays() {
    let d = Dialect::ardupilotmega();
    let hb = apm::MavMessage::HEARTBEAT(apm::HEARTBEAT_DATA {
        custom_mode: 393_216,
        mavtype: apm::MavType::MAV_TYPE_QUADROTOR,
        autopilot: apm::MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: apm::MavModeFlag::from_bits_retain(128 | 1 | 2),
        system_status: apm::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    let v = crate_values(&hb, &d).unwrap();
    let one = |k: &str| v[k].join(",");
    assert_eq!(one("custom_mode"), "393216");
    assert_eq!(one("type"), "2");
    assert_eq!(one("autopilot"), "12");
    assert_eq!(one("base_mode"), "131");
    assert_eq!(one("system_status"), "4");
    let mut text = [0u8; 50];
    text[..2].copy_from_slice(b"hi");
    let st = apm::MavMessage::STATUSTEXT(apm::STATUSTEXT_DATA {
        severity: apm::MavSeverity::MAV_SEVERITY_WARNING,
        text: text.into(),
        id: 3,
        chunk_seq: 0,
    });
    let v = crate_values(&st, &d).unwrap();
    assert_eq!(v["text"].len(), 50);
    assert_eq!(v["text"][..3], ["104", "105", "0"]);
    assert_eq!(v["severity"], ["4"]);
    assert_eq!(
        split_top("a: [1, 2], b: X(Y | 0x1)", ", "),
        ["a: [1, 2]", "b: X(Y | 0x1)"]
    );
}
