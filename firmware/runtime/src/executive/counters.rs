//! The firmware's counters as one JSON document (docs/reliability.md §2): what every link's
//! parser dropped ([`LinkStats`]), what the autopilot refused ([`AutopilotStats`]), the
//! executive's tick statistics ([`DeadlineStats`]) and, with `--signing-key`, the client
//! links' signing counters (docs/reliability.md §3; `null` without a key, when nothing was
//! verified). `cbfly-fw --counters-out FILE` writes it when the firmware stops; `cbfly-sim
//! sitl` asks for it and folds it into its summary.json (`sitl.firmware_counters`), so a test
//! or a user sees, from outside, which frames were dropped on which port and which messages
//! were refused.
//!
//! A link's figures are one JSON object ([`LinkCounters`]); a new per-link figure (e.g. the
//! signing checks' refusals) is one more field of it and one more entry in
//! [`LinkCounters::to_json`].

use std::fmt::Write as _;

use cbfly_link::signing::SigningStats;
use cbfly_link::LinkStats;

use super::realtime::log::json_string;
use super::{DeadlineStats, Executive, Timing};
use crate::autopilot::AutopilotStats;
use crate::client_signing::SetupStats;
use crate::streams::LinkKind;

/// One link's figures.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkCounters {
    /// `sim`, `api` or `gcs`.
    pub name: &'static str,
    /// The transport, as it describes itself (`udp:LOCAL -> REMOTE`, ...); `None` for the
    /// simulator link, which the executive does not own.
    pub describe: Option<String>,
    /// What the link's parser accepted and dropped.
    pub parser: LinkStats,
    /// Frames this side dropped on sending (a full outbox, or a full socket buffer: a
    /// client not reading); `None` for the simulator link, whose sends block instead.
    pub send_drops: Option<u64>,
}

/// Every counter the firmware keeps, at one moment.
#[derive(Debug, Clone, PartialEq)]
pub struct Counters {
    /// `lockstep` or `realtime`.
    pub timing: &'static str,
    /// The simulator link first, then each client link.
    pub links: Vec<LinkCounters>,
    /// The autopilot's refusals.
    pub autopilot: AutopilotStats,
    /// Ticks and (real time) deadline misses.
    pub deadline: DeadlineStats,
    /// The client links' signing (one verifier for all): whether it is on now, the
    /// verifier's and SETUP_SIGNING's counters; `None` when no key was given.
    pub signing: Option<(bool, SigningStats, SetupStats)>,
}

fn kind_name(k: LinkKind) -> &'static str {
    match k {
        LinkKind::Sim => "sim",
        LinkKind::Api => "api",
        LinkKind::Gcs => "gcs",
    }
}

impl LinkCounters {
    /// `{"name": .., "describe": .., "parser": {..}}`.
    pub fn to_json(&self) -> String {
        let p = &self.parser;
        let describe = self
            .describe
            .as_deref()
            .map_or_else(|| "null".to_string(), json_string);
        let send_drops = self
            .send_drops
            .map_or_else(|| "null".to_string(), |n| n.to_string());
        format!(
            "{{\"name\": \"{}\", \"describe\": {describe}, \"parser\": {{\"frames\": {}, \
             \"garbage_bytes\": {}, \"crc_errors\": {}, \"unknown_messages\": {}, \
             \"bad_headers\": {}, \"truncated\": {}, \"errors\": {}}}, \"send_drops\": \
             {send_drops}}}",
            self.name,
            p.frames,
            p.garbage_bytes,
            p.crc_errors,
            p.unknown_messages,
            p.bad_headers,
            p.truncated,
            p.errors()
        )
    }
}

impl Counters {
    /// The JSON document (format `cbfly-fw counters 1`).
    pub fn to_json(&self) -> String {
        let a = &self.autopilot;
        let d = &self.deadline;
        let links: Vec<String> = self.links.iter().map(LinkCounters::to_json).collect();
        let mut s = String::new();
        let _ = writeln!(s, "{{");
        let _ = writeln!(s, "  \"format\": \"cbfly-fw counters 1\",");
        let _ = writeln!(s, "  \"timing\": \"{}\",", self.timing);
        let _ = writeln!(s, "  \"links\": [\n    {}\n  ],", links.join(",\n    "));
        let _ = writeln!(
            s,
            "  \"autopilot\": {{\"ticks\": {}, \"bad_states\": {}, \"bad_obstacles\": {}, \
             \"state_losses\": {}, \"bad_setpoints\": {}, \"foreign_frames\": {}, \
             \"not_for_us\": {}, \"param_lists_dropped\": {}, \"stale_states\": {}, \
             \"sim_restarts\": {}, \"sim_pauses\": {}}},",
            a.ticks,
            a.bad_states,
            a.bad_obstacles,
            a.state_losses,
            a.bad_setpoints,
            a.foreign_frames,
            a.not_for_us,
            a.param_lists_dropped,
            a.stale_states,
            a.sim_restarts,
            a.sim_pauses
        );
        // Lockstep has no deadlines: its misses and lateness were not measured.
        let rt = self.timing == "realtime";
        let measured = |v: String| if rt { v } else { "null".to_string() };
        // The lockstep ticks' CPU timing, when it was asked for (`--tick-cpu-time`).
        let cpu = |v: String| {
            if d.cpu_measured && !rt {
                v
            } else {
                "null".to_string()
            }
        };
        let mean = (d.ticks > 0).then(|| d.total_compute_us / d.ticks as f64);
        let _ = writeln!(
            s,
            "  \"executive\": {{\"ticks\": {}, \"deadline_misses\": {}, \"max_start_late_us\": {}, \
             \"max_compute_us\": {}, \"mean_compute_us\": {}, \"cpu_overruns\": {}, \
             \"wall_overruns\": {}, \"max_cpu_us\": {}, \"first_cpu_overruns_s\": {}, \
             \"cpu_above_wall\": {}}}",
            d.ticks,
            measured(d.deadline_misses.to_string()),
            measured(d.max_start_late_us.to_string()),
            measured(d.max_compute_us.to_string()),
            measured(mean.map_or_else(|| "null".to_string(), |m| m.to_string())),
            cpu(d.cpu_overruns.to_string()),
            cpu(d.wall_overruns.to_string()),
            cpu(d.max_cpu_us.to_string()),
            cpu(first_overruns(d)),
            cpu(d.cpu_above_wall.to_string())
        );
        s.truncate(s.trim_end().len());
        let signing = self.signing.map_or_else(
            || "null".to_string(),
            |(on, v, u)| {
                format!(
                    "{{\"on\": {on}, \"accepted_signed\": {}, \"accepted_unsigned\": {}, \
                     \"unsigned_refused\": {}, \"bad_signature\": {}, \"replayed\": {}, \
                     \"stale_stream\": {}, \"table_full\": {}, \"setup_key_replaced\": {}, \
                     \"setup_turned_off\": {}, \"setup_refused_no_key\": {}, \
                     \"setup_refused_unsigned\": {}, \"setup_refused_invalid\": {}, \
                     \"setup_other_target\": {}}}",
                    v.accepted_signed,
                    v.accepted_unsigned,
                    v.unsigned_refused,
                    v.bad_signature,
                    v.replayed,
                    v.stale_stream,
                    v.table_full,
                    u.key_replaced,
                    u.turned_off,
                    u.refused_no_key,
                    u.refused_unsigned,
                    u.refused_invalid,
                    u.other_target
                )
            },
        );
        let _ = writeln!(s, ",\n  \"signing\": {signing}");
        let _ = writeln!(s, "}}");
        s
    }
}

/// The simulator times of the first CPU overruns kept, as a JSON array of seconds.
fn first_overruns(d: &DeadlineStats) -> String {
    let kept = (d.cpu_overruns as usize).min(d.first_cpu_overruns_us.len());
    let times: Vec<String> = d.first_cpu_overruns_us[..kept]
        .iter()
        .map(|&t| (t as f64 / 1e6).to_string())
        .collect();
    format!("[{}]", times.join(", "))
}

impl Executive {
    /// Every counter as it stands (module header).
    pub fn counters(&self) -> Counters {
        let mut links = vec![LinkCounters {
            name: kind_name(LinkKind::Sim),
            describe: None,
            parser: self.link_stats(),
            send_drops: None,
        }];
        links.extend(self.client_links().iter().map(|c| LinkCounters {
            name: kind_name(c.kind),
            describe: Some(c.describe().to_string()),
            parser: c.stats(),
            send_drops: Some(c.send_drops()),
        }));
        Counters {
            timing: match self.timing {
                Timing::Lockstep => "lockstep",
                Timing::RealTime => "realtime",
            },
            links,
            autopilot: self.autopilot.stats(),
            deadline: self.deadline_stats(),
            signing: self.signing().was_required().then(|| {
                let s = self.signing();
                (s.key().is_some(), s.stats(), s.setup_stats())
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autopilot::Autopilot;

    #[test]
    fn the_document_names_every_link_and_counter() {
        let mut e = Executive::new(Autopilot::new(), Timing::Lockstep, true);
        e.autopilot.stats.bad_setpoints = 3;
        let c = e.counters();
        assert_eq!(c.links.len(), 1);
        let j = c.to_json();
        assert!(j.contains("\"format\": \"cbfly-fw counters 1\""), "{j}");
        assert!(j.contains("\"name\": \"sim\", \"describe\": null"), "{j}");
        assert!(j.contains("\"bad_setpoints\": 3"), "{j}");
        // Lockstep measures no deadlines.
        assert!(j.contains("\"deadline_misses\": null"), "{j}");
        // No key: nothing was verified.
        assert!(j.contains("\"signing\": null"), "{j}");
        e.set_signing_key(Some(cbfly_link::signing::SecretKey::new([1; 32])));
        let j = e.counters().to_json();
        assert!(
            j.contains("\"signing\": {\"on\": true, \"accepted_signed\": 0,"),
            "{j}"
        );
        assert!(serde_like_balanced(&j), "{j}");
    }

    /// Braces and brackets balance (the document stays one JSON object).
    fn serde_like_balanced(j: &str) -> bool {
        let opens = j.matches(['{', '[']).count();
        let closes = j.matches(['}', ']']).count();
        opens == closes && j.trim_end().ends_with('}')
    }
}
