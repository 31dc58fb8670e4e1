//! Monte-Carlo safety campaigns (`cbfly-sim campaign`, docs/campaign.md): thousands of
//! randomized flights of the paper's closed-form safety filters, each through the firmware's
//! f32 code path, judged on the plant's true state; sharded so that a cluster's own scheduler
//! (a Slurm job array, a Kubernetes Indexed Job) runs the slices, and merged exactly.
//!
//! - [`spec`]: the campaign file and its validation;
//! - [`draw`]: the random stream of scenario k, from (seed, k) alone;
//! - [`generate`]: scenario k as a scenario file's text;
//! - [`fly`]: one flight and its record;
//! - [`results`]: results.json, flights.json, the merge and the worst cases (pure);
//! - [`figures`]: the histograms;
//! - this module: flying a slice on several threads, and writing a run's directory.

pub mod draw;
pub mod figures;
pub mod fly;
pub mod generate;
pub mod results;
pub mod spec;

use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use fly::FlightRecord;
use results::{FlightsFile, Shard};
pub use spec::Campaign;

/// Flies the slice `shard` of `campaign` on `jobs` threads; `progress(done, total)` after each
/// flight. The records come back in k order whatever the threads did.
pub fn run(
    campaign: &Campaign,
    shard: Shard,
    jobs: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> FlightsFile {
    let range = shard.range(campaign.file.count);
    let total = (range.end - range.start) as usize;
    let next = AtomicU64::new(range.start);
    let done = Mutex::new(Vec::with_capacity(total));
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, total.max(1)) {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                if k >= range.end {
                    return;
                }
                let record = fly::fly(&generate::scenario(campaign, k));
                let n = {
                    let mut d = done
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner);
                    d.push(record);
                    d.len()
                };
                progress(n, total);
            });
        }
    });
    let mut flights = done
        .into_inner()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    flights.sort_by_key(|f: &FlightRecord| f.k);
    FlightsFile {
        campaign: campaign.file.name.clone(),
        seed: campaign.file.seed,
        count: campaign.file.count,
        shard,
        campaign_file: campaign.source.clone(),
        flights,
    }
}

/// What a run wrote.
#[derive(Debug, Clone)]
pub struct Written {
    /// flights.json.
    pub flights: PathBuf,
    /// results.json (whole campaigns only).
    pub results: Option<PathBuf>,
    /// The worst cases' scenario files.
    pub worst: Vec<PathBuf>,
    /// histograms.png (whole campaigns only).
    pub histograms_png: Option<PathBuf>,
}

fn json<T: serde::Serialize>(value: &T) -> io::Result<String> {
    let mut text = serde_json::to_string_pretty(value).map_err(io::Error::other)?;
    text.push('\n');
    Ok(text)
}

/// Reads DIR/flights.json.
pub fn read_flights(dir: &Path) -> Result<FlightsFile, String> {
    let path = dir.join("flights.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// Writes `file` into `dir`: flights.json; for a whole campaign also results.json, worst/
/// (the worst cases' scenario files, rebuilt from the campaign file with a header saying
/// what each did) and the histograms.
pub fn write(dir: &Path, file: &FlightsFile) -> Result<Written, String> {
    let io = |p: &Path, e: io::Error| format!("cannot write {}: {e}", p.display());
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let flights = dir.join("flights.json");
    std::fs::write(&flights, json(file).map_err(|e| io(&flights, e))?)
        .map_err(|e| io(&flights, e))?;
    let mut written = Written {
        flights,
        results: None,
        worst: Vec::new(),
        histograms_png: None,
    };
    if file.shard != Shard::WHOLE {
        return Ok(written);
    }
    let campaign = Campaign::from_toml(&file.campaign_file, "flights.json campaign_file")
        .map_err(|e| e.to_string())?;
    let r = results::results(file);
    let path = dir.join("results.json");
    std::fs::write(&path, json(&r).map_err(|e| io(&path, e))?).map_err(|e| io(&path, e))?;
    written.results = Some(path);
    let worst_dir = dir.join("worst");
    if worst_dir.exists() {
        std::fs::remove_dir_all(&worst_dir).map_err(|e| io(&worst_dir, e))?;
    }
    std::fs::create_dir_all(&worst_dir).map_err(|e| io(&worst_dir, e))?;
    for w in &r.worst {
        let g = generate::scenario(&campaign, w.k);
        let f = &file.flights[w.k as usize];
        let path = dir.join(&w.file);
        let header = worst_header(f, &w.why);
        std::fs::write(&path, format!("{header}{}", g.text)).map_err(|e| io(&path, e))?;
        written.worst.push(path);
    }
    let svg = figures::histograms(&r, file);
    let svg_path = dir.join("histograms.svg");
    std::fs::write(&svg_path, &svg).map_err(|e| io(&svg_path, e))?;
    let png = crate::png::svg_to_png(&svg, 1.5)?;
    let png_path = dir.join("histograms.png");
    std::fs::write(&png_path, png).map_err(|e| io(&png_path, e))?;
    written.histograms_png = Some(png_path);
    Ok(written)
}

/// The comment at the top of a worst case's file: where it came from and what it did.
fn worst_header(f: &FlightRecord, why: &str) -> String {
    let mut h = format!(
        "# Worst case ({why}) of a cbfly campaign: `cbfly-sim run` flies this file as it is\n\
         # (`--transport inline` is the campaign's own path; every lockstep transport flies it\n\
         # the same).\n# status: {:?}\n",
        f.status
    );
    if let Some(reason) = &f.reason {
        h.push_str(&format!("# reason: {}\n", reason.replace('\n', " ")));
    }
    if let Some(m) = &f.flight {
        let show = |x: Option<f64>| x.map_or_else(|| "null".to_string(), |x| format!("{x:.4}"));
        h.push_str(&format!(
            "# min true clearance to a surface {} m, min true distance - sqrt(delta) {} m,\n\
             # min true h - delta {} m^2, {} collision samples, stall {} s, filter active {} s\n",
            show(m.min_clearance_m),
            show(m.min_margin_over_sqrt_delta_m),
            show(m.min_true_h_minus_delta_m2),
            m.collision_samples,
            show(m.stall_s),
            show(m.filter_active_s)
        ));
    }
    h
}
