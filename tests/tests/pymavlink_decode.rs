//! pymavlink, the MAVLink reference most users' scripts run on, reads what cbfly writes: a
//! telemetry log (host-sim's `TlogWriter`) holding frames of every message in
//! `cbfly_link::messages` — each one all-0x80 (every signed field negative, every unsigned one
//! above the signed range: a signedness probe whose floats stay finite), all-0x7F, all-0xFF
//! (when its floats stay finite), all-zero (a 1-byte payload), six seeded random payloads of
//! full length and one whose tail is zero (truncated on the wire), plus the simulator's own
//! HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION and ODOMETRY (NaN covariances included) — is
//! decoded by pymavlink (`tests/python/decode_tlog.py`), and every value pymavlink reports is
//! compared with what the Rust struct held, field by field, extensions and arrays included.
//! Beyond the values, per frame: pymavlink accepted the CRC (no BAD_DATA, no receive errors),
//! its CRC_EXTRA, full payload length and wire field order equal ours, the header and the tlog
//! timestamp came through, and pymavlink's own encoder, re-packing the decoded message under
//! the same header, produces our frame byte for byte. Finally `mavlogdump.py --format json`
//! (and plain) read the log, exit 0 and list every message, none as bad data.
//! Python comes from `CBFLY_PYTHON`, else `<workspace>/.venv/bin/python`
//! (`scripts/setup-python` creates it); without either the test fails, by design: this is the
//! independent check of the generated codec.

use std::fmt::Debug;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use cbfly_link::codec::PayloadReader;
use cbfly_link::geo::LocalFrame;
use cbfly_link::{encode, for_each_message, Header, Message, MAX_FRAME_LEN};
use cbfly_sim::sitl::sensors::{self, TrueState};
use cbfly_sim::tlog::TlogWriter;
use cbfly_tests::fields::{
    has_non_finite_float, is_float_text, mavlink_name, parse_debug, Rng, RustValue,
};

/// The first record's timestamp (2023-11-14, µs since the Unix epoch), then one per 4 ms.
const T0_US: u64 = 1_700_000_000_000_000;
const STEP_US: u64 = 4_000;
/// Random payloads per message (besides the fixed patterns).
const RANDOM_PER_MESSAGE: u64 = 6;

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

const SETUP_HINT: &str = "this test needs Python with pymavlink: run `scripts/setup-python` \
     (it creates <workspace>/.venv with pymavlink), or set CBFLY_PYTHON to a Python that has \
     pymavlink 2.4";

/// The Python that has pymavlink: `CBFLY_PYTHON`, else the workspace's `.venv`.
fn python() -> PathBuf {
    let py = match std::env::var_os("CBFLY_PYTHON") {
        Some(p) => PathBuf::from(p),
        None => {
            let venv = workspace_root().join(".venv/bin/python");
            assert!(
                venv.exists(),
                "no CBFLY_PYTHON and no {}: {SETUP_HINT}",
                venv.display()
            );
            venv
        }
    };
    let probe = Command::new(&py)
        .args(["-c", "import pymavlink, sys; print(pymavlink.__file__)"])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}; {SETUP_HINT}", py.display()));
    assert!(
        probe.status.success(),
        "{} cannot import pymavlink ({}): {SETUP_HINT}",
        py.display(),
        String::from_utf8_lossy(&probe.stderr).trim()
    );
    py
}

/// One frame written to the log and what the Rust struct held.
struct Sent {
    name: &'static str,
    id: u32,
    crc_extra: u8,
    payload_len: usize,
    label: String,
    header: Header,
    time_us: u64,
    frame: Vec<u8>,
    debug: String,
    fields: Vec<(String, RustValue)>,
}

struct Log {
    sent: Vec<Sent>,
}

impl Log {
    /// Encodes `msg` as the next frame; returns false (and writes nothing) if `keep_non_finite`
    /// is false and a float field is NaN or infinite.
    fn push<M: Message + Debug>(&mut self, msg: &M, label: String, keep_non_finite: bool) -> bool {
        let debug = format!("{msg:?}");
        let fields = parse_debug(&debug).unwrap_or_else(|e| panic!("{}: {e}", M::NAME));
        if !keep_non_finite && has_non_finite_float(&fields) {
            return false;
        }
        let i = self.sent.len();
        let header = Header {
            system_id: (i * 7 % 250) as u8 + 1,
            component_id: (i * 13 % 250) as u8 + 1,
            sequence: i as u8,
        };
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(header, msg, &mut buf);
        self.sent.push(Sent {
            name: M::NAME,
            id: M::ID,
            crc_extra: M::CRC_EXTRA,
            payload_len: M::PAYLOAD_LEN,
            label,
            header,
            time_us: T0_US + STEP_US * i as u64,
            frame: buf[..n].to_vec(),
            debug,
            fields,
        });
        true
    }

    /// The fixed patterns and the seeded random payloads of one message type.
    fn push_variants<M: Message + Debug>(&mut self) {
        let n = M::PAYLOAD_LEN;
        let decode = |b: &[u8]| M::read_payload(&mut PayloadReader::new(b));
        // Fixed patterns: 0x80 and 0x7F give finite floats; 0xFF gives NaN floats, so it is
        // kept only for messages without floats.
        assert!(
            self.push(&decode(&vec![0x80; n]), "all 0x80".into(), false),
            "{}: 0x80 bytes decode to a non-finite float",
            M::NAME
        );
        assert!(self.push(&decode(&vec![0x7F; n]), "all 0x7F".into(), false));
        self.push(&decode(&vec![0xFF; n]), "all 0xFF".into(), false);
        assert!(self.push(&decode(&vec![0; n]), "all zero".into(), false));
        let mut rng = Rng(0xCBF1_0000_0000 ^ u64::from(M::ID));
        let random = |rng: &mut Rng, zero_tail: usize| loop {
            let mut b = rng.bytes(n);
            if zero_tail == 0 {
                // Full length on the wire: the last byte is not zero.
                b[n - 1] |= 1;
            } else {
                b[n - zero_tail..].fill(0);
            }
            let m = decode(&b);
            let fields = parse_debug(&format!("{m:?}")).expect("debug parses");
            if !has_non_finite_float(&fields) {
                return m;
            }
        };
        for k in 0..RANDOM_PER_MESSAGE {
            let m = random(&mut rng, 0);
            assert!(self.push(&m, format!("random #{k}"), false));
        }
        let m = random(&mut rng, n.div_ceil(3));
        assert!(self.push(&m, "random, tail zero".into(), false));
    }

    /// What the simulator sends, from a few true states.
    fn push_simulator_messages(&mut self) {
        let home = LocalFrame::px4_sitl();
        let (s, c) = (0.35f64).sin_cos();
        let states = [
            TrueState::default(),
            TrueState {
                time_usec: 12_345_678,
                pos_ned_m: [123.456, -78.9, -20.25],
                vel_ned_m_s: [1.234, -2.345, 0.567],
                world_from_body: [c, 0.3 * s, -0.4 * s, (1.0f64 - 0.25).sqrt() * s],
                rate_frd_rad_s: [0.1, -0.25, 1.5],
                specific_force_frd_m_s2: [0.5, -0.3, -10.2],
            },
            TrueState {
                time_usec: u64::MAX / 3,
                pos_ned_m: [-9_000.0, 9_500.0, 300.0],
                vel_ned_m_s: [-40.0, 0.04, -12.0],
                world_from_body: [0.0, 1.0, 0.0, 0.0],
                rate_frd_rad_s: [-3.0, 3.0, -0.001],
                specific_force_frd_m_s2: [20.0, -15.0, 30.0],
            },
        ];
        for (k, st) in states.iter().enumerate() {
            self.push(
                &sensors::hil_sensor(st, &home),
                format!("sim state {k}"),
                true,
            );
            self.push(&sensors::hil_gps(st, &home), format!("sim state {k}"), true);
            self.push(
                &sensors::hil_state_quaternion(st, &home),
                format!("sim state {k}"),
                true,
            );
            self.push(&sensors::odometry(st), format!("sim state {k}"), true);
        }
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).ok())
        .collect()
}

/// The range of a MAVLink integer type.
fn int_range(t: &str) -> Option<(i128, i128)> {
    Some(match t {
        "uint8_t" => (0, u8::MAX.into()),
        "int8_t" => (i8::MIN.into(), i8::MAX.into()),
        "uint16_t" => (0, u16::MAX.into()),
        "int16_t" => (i16::MIN.into(), i16::MAX.into()),
        "uint32_t" => (0, u32::MAX.into()),
        "int32_t" => (i32::MIN.into(), i32::MAX.into()),
        "uint64_t" => (0, u64::MAX.into()),
        "int64_t" => (i64::MIN.into(), i64::MAX.into()),
        _ => return None,
    })
}

/// pymavlink's reading of a `char[N]` as text: up to the first NUL, ASCII, each other byte
/// replaced by U+FFFD.
fn pymavlink_text(bytes: &[u8]) -> String {
    bytes
        .iter()
        .take_while(|&&b| b != 0)
        .map(|&b| if b < 0x80 { b as char } else { '\u{FFFD}' })
        .collect()
}

/// Compares one field pymavlink decoded (`F` line, already split) with the Rust value.
fn compare_field(line: &[&str], rust: &RustValue, errs: &mut Vec<String>, ctx: &str) {
    let (name, ftype, kind) = (line[1], line[2], line[4]);
    let array_len: usize = line[3].parse().expect("array length");
    let ctx = format!("{ctx} field {name} ({ftype}[{array_len}])");
    let items = rust.items();
    match (rust, array_len) {
        (RustValue::Scalar(_), 0) => {}
        (RustValue::Array(v), n) if n > 0 && v.len() == n => {}
        _ => {
            errs.push(format!(
                "{ctx}: Rust holds {rust:?}, pymavlink an array of {array_len}"
            ));
            return;
        }
    }
    match kind {
        "s" => {
            let bytes: Option<Vec<u8>> = items.iter().map(|x| x.parse::<u8>().ok()).collect();
            let Some(bytes) = bytes else {
                errs.push(format!("{ctx}: Rust char array is not bytes: {rust:?}"));
                return;
            };
            let mut stripped = bytes.as_slice();
            while let [head @ .., 0] = stripped {
                stripped = head;
            }
            if line[5] != "?" && unhex(line[5]).as_deref() != Some(stripped) {
                errs.push(format!(
                    "{ctx}: raw bytes: pymavlink {} vs Rust {}",
                    line[5],
                    hex(stripped)
                ));
            }
            let text = unhex(line[6]).and_then(|b| String::from_utf8(b).ok());
            if text.as_deref() != Some(pymavlink_text(&bytes).as_str()) {
                errs.push(format!(
                    "{ctx}: text: pymavlink {text:?} vs Rust {:?}",
                    pymavlink_text(&bytes)
                ));
            }
        }
        "f" => {
            let py: Vec<&str> = line[5].split(',').collect();
            if py.len() != items.len() {
                errs.push(format!("{ctx}: {} values from pymavlink", py.len()));
                return;
            }
            for (k, (p, r)) in py.iter().zip(&items).enumerate() {
                if !is_float_text(r) {
                    errs.push(format!(
                        "{ctx}[{k}]: Rust holds an integer {r}, MAVLink a {ftype}"
                    ));
                    continue;
                }
                let Ok(p) = p.parse::<f64>() else {
                    errs.push(format!("{ctx}[{k}]: pymavlink value {p} does not parse"));
                    continue;
                };
                // The exact value Rust holds, widened to f64 as pymavlink's float is.
                let exact = match ftype {
                    "float" => r.parse::<f32>().map(f64::from).ok(),
                    "double" => r.parse::<f64>().ok(),
                    _ => None,
                };
                let Some(r) = exact else {
                    errs.push(format!("{ctx}[{k}]: Rust {r} as a {ftype}: unexpected"));
                    continue;
                };
                let same = (p.is_nan() && r.is_nan()) || p.to_bits() == r.to_bits();
                if !same {
                    errs.push(format!("{ctx}[{k}]: pymavlink {p:e} vs Rust {r:e}"));
                }
            }
        }
        "i" => {
            let Some((lo, hi)) = int_range(ftype) else {
                errs.push(format!("{ctx}: unknown integer type"));
                return;
            };
            let py: Vec<&str> = line[5].split(',').collect();
            if py.len() != items.len() {
                errs.push(format!("{ctx}: {} values from pymavlink", py.len()));
                return;
            }
            for (k, (p, r)) in py.iter().zip(&items).enumerate() {
                match (p.parse::<i128>(), r.parse::<i128>()) {
                    (Ok(p), Ok(r)) if p == r && (lo..=hi).contains(&r) => {}
                    (Ok(p), Ok(r)) => errs.push(format!(
                        "{ctx}[{k}]: pymavlink {p} vs Rust {r} (range {lo}..={hi})"
                    )),
                    _ => errs.push(format!(
                        "{ctx}[{k}]: pymavlink {p} vs Rust {r}: not integers"
                    )),
                }
            }
        }
        _ => errs.push(format!("{ctx}: unknown kind {kind}")),
    }
}

/// Compares pymavlink's decode (`MSG` … `KEYS` lines) with frame `index` of the log.
fn compare_message(lines: &[Vec<&str>], index: usize, s: &Sent, errs: &mut Vec<String>) {
    let m = &lines[0];
    let ctx = format!("#{index} {} ({})", s.name, s.label);
    let check = |errs: &mut Vec<String>, what: &str, py: &str, rust: String| {
        if py != rust {
            errs.push(format!("{ctx}: {what}: pymavlink {py} vs Rust {rust}"));
        }
    };
    check(errs, "name", m[2], s.name.to_string());
    check(errs, "id", m[3], s.id.to_string());
    check(errs, "seq", m[4], s.header.sequence.to_string());
    check(errs, "sysid", m[5], s.header.system_id.to_string());
    check(errs, "compid", m[6], s.header.component_id.to_string());
    match m[7].parse::<f64>() {
        Ok(t) if (t * 1e6 - s.time_us as f64).abs() <= 1.0 => {}
        _ => errs.push(format!(
            "{ctx}: tlog timestamp {} vs {} µs",
            m[7], s.time_us
        )),
    }
    check(errs, "CRC_EXTRA", m[8], s.crc_extra.to_string());
    check(errs, "payload length", m[9], s.payload_len.to_string());
    check(errs, "signed", m[10], "0".into());
    let n = s.frame.len();
    let crc = u16::from_le_bytes([s.frame[n - 2], s.frame[n - 1]]);
    check(errs, "CRC", m[11], crc.to_string());
    check(errs, "frame as read", m[12], hex(&s.frame));
    check(errs, "frame re-packed by pymavlink", m[13], hex(&s.frame));
    let rust_names: Vec<&str> = s.fields.iter().map(|(n, _)| mavlink_name(n)).collect();
    check(errs, "wire field order", m[14], rust_names.join(","));
    let mut sorted = rust_names.clone();
    sorted.sort_unstable();
    let mut field_lines = 0;
    for l in &lines[1..] {
        match l[0] {
            "F" => {
                field_lines += 1;
                match s.fields.iter().find(|(n, _)| mavlink_name(n) == l[1]) {
                    Some((_, v)) => compare_field(l, v, errs, &ctx),
                    None => errs.push(format!("{ctx}: pymavlink field {} missing in Rust", l[1])),
                }
            }
            "KEYS" => check(errs, "to_dict() keys", l[1], sorted.join(",")),
            other => errs.push(format!("{ctx}: unexpected line {other}")),
        }
    }
    if field_lines != s.fields.len() {
        errs.push(format!(
            "{ctx}: pymavlink reports {field_lines} fields, Rust has {} ({})",
            s.fields.len(),
            s.debug
        ));
    }
}

fn run(cmd: &mut Command) -> Output {
    cmd.output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}; {SETUP_HINT}"))
}

#[test]
fn pymavlink_decodes_every_message_as_cbfly_encodes_it() {
    let py = python();
    let mut log = Log { sent: Vec::new() };
    macro_rules! variants {
        ($t:ty) => {
            log.push_variants::<$t>();
        };
    }
    for_each_message!(variants);
    let mut kinds = 0;
    macro_rules! count {
        ($t:ty) => {
            kinds += 1;
            assert!(
                log.sent.iter().any(|s| s.id == <$t>::ID),
                "{} not in the log",
                <$t>::NAME
            );
        };
    }
    for_each_message!(count);
    assert_eq!(kinds, cbfly_link::messages::KNOWN.len());
    log.push_simulator_messages();

    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("pymavlink_decode");
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("all_messages.tlog");
    let mut w = TlogWriter::create(&path).expect("create tlog");
    for s in &log.sent {
        w.record(s.time_us, &s.frame).expect("write tlog");
    }
    w.flush().expect("flush tlog");
    drop(w);

    let script = workspace_root().join("tests/python/decode_tlog.py");
    let out = run(Command::new(&py).arg(&script).arg(&path));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{} failed on {}: {}",
        script.display(),
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );

    let lines: Vec<Vec<&str>> = stdout.lines().map(|l| l.split('\t').collect()).collect();
    let mut errs = Vec::new();
    let mut groups: Vec<Vec<Vec<&str>>> = Vec::new();
    let mut stats = None;
    for l in &lines {
        match l[0] {
            "MSG" => groups.push(vec![l.clone()]),
            "F" | "KEYS" => match groups.last_mut() {
                Some(g) => g.push(l.clone()),
                None => errs.push(format!("field line before any message: {l:?}")),
            },
            "BAD" => errs.push(format!("pymavlink reports bad data: {}: {}", l[1], l[2])),
            "UNKNOWN" => errs.push(format!(
                "pymavlink does not know message {}: {}",
                l[1], l[2]
            )),
            "STATS" => stats = Some(l.clone()),
            _ => errs.push(format!("unexpected output line {l:?}")),
        }
    }
    let stats = stats.expect("the script prints STATS");
    let expect = log.sent.len().to_string();
    if (stats[1], stats[2], stats[3], stats[4]) != (expect.as_str(), "0", expect.as_str(), "0") {
        errs.push(format!(
            "pymavlink decoded {} messages, {} bad data, received {} packets, {} receive errors; \
             wrote {expect} frames",
            stats[1], stats[2], stats[3], stats[4]
        ));
    }
    // Match decoded messages to the frames written by header (unique per frame here), so a
    // frame pymavlink dropped is named rather than shifting every comparison after it.
    let key = |h: &Header| format!("{}/{}/{}", h.sequence, h.system_id, h.component_id);
    let mut decoded = std::collections::HashMap::new();
    for g in &groups {
        decoded.insert(format!("{}/{}/{}", g[0][4], g[0][5], g[0][6]), g);
    }
    assert_eq!(decoded.len(), groups.len(), "headers are unique per frame");
    for (i, s) in log.sent.iter().enumerate() {
        match decoded.get(&key(&s.header)) {
            Some(g) => compare_message(g, i, s, &mut errs),
            None => errs.push(format!(
                "#{i} {} ({}) not decoded by pymavlink: {}",
                s.name,
                s.label,
                hex(&s.frame)
            )),
        }
    }
    assert!(
        errs.is_empty(),
        "{} mismatches between pymavlink and cbfly (log: {}):\n{}",
        errs.len(),
        path.display(),
        errs.iter().take(60).cloned().collect::<Vec<_>>().join("\n")
    );

    // mavlogdump, as a user would run it: exit 0, every message listed, in order, no bad data.
    for format in ["json", "standard"] {
        let out = run(Command::new(&py)
            .args([
                "-m",
                "pymavlink.tools.mavlogdump",
                "--format",
                format,
                "--show-source",
            ])
            .arg(&path)
            .env_remove("MAVLINK20")
            .env_remove("MAVLINK_DIALECT"));
        let stdout = String::from_utf8_lossy(&out.stdout);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success(),
            "mavlogdump --format {format} failed: {stderr}"
        );
        assert!(
            !stdout.contains("BAD_DATA") && !stdout.to_lowercase().contains("bad data"),
            "mavlogdump --format {format} reports bad data:\n{stdout}"
        );
        // One record per message: a JSON object per line, or (standard) a line that starts
        // with the record's date; a STATUSTEXT's random text may hold a newline of its own.
        let starts = if format == "json" {
            "{\"meta\""
        } else {
            "2023-11-14 "
        };
        let records = stdout.lines().filter(|l| l.starts_with(starts)).count();
        assert_eq!(
            records,
            log.sent.len(),
            "mavlogdump --format {format} lists every message:\n{stdout}\n{stderr}"
        );
        // In the order written.
        let mut at = 0;
        for s in &log.sent {
            let tag = if format == "json" {
                format!("\"type\": \"{}\"", s.name)
            } else {
                format!(": {} {{", s.name)
            };
            match stdout[at..].find(&tag) {
                Some(i) => at += i + tag.len(),
                None => panic!(
                    "mavlogdump --format {format}: {} ({}) missing after byte {at}",
                    s.name, s.label
                ),
            }
        }
    }
}

#[test]
fn the_debug_parser_reads_every_field() {
    let mut m = cbfly_link::messages::Statustext::default();
    m.text[0] = b'h';
    m.id = 513;
    let f = parse_debug(&format!("{m:?}")).unwrap();
    assert_eq!(f.len(), 4);
    assert_eq!(f[0], ("severity".into(), RustValue::Scalar("0".into())));
    assert_eq!(f[1].0, "text");
    assert_eq!(f[1].1.items().len(), 50);
    assert_eq!(f[1].1.items()[0], "104");
    assert_eq!(f[2], ("id".into(), RustValue::Scalar("513".into())));
    let o = sensors::odometry(&TrueState::default());
    let f = parse_debug(&format!("{o:?}")).unwrap();
    assert_eq!(f.len(), 18);
    assert!(has_non_finite_float(&f));
    assert_eq!(f[4].1.items(), ["1.0", "0.0", "0.0", "0.0"]);
    assert_eq!(mavlink_name("type_"), "type");
    assert_eq!(pymavlink_text(b"ab\xffc\0d"), "ab\u{FFFD}c");
}
