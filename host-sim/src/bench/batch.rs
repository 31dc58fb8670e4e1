//! Batch timing of short calls with `std::time::Instant`: a call of a few nanoseconds to a few
//! microseconds is timed as a batch of many back-to-back calls per sample, so that the clock's
//! own cost (~20 ns a reading) and resolution vanish in the batch, and many samples give a
//! median that a burst of noise from another process does not move.
//!
//! [`time_calls_ns`] first calibrates (runs the call for a twentieth of the budget to estimate
//! its cost), then sizes the batch so that the samples fill the rest of the budget
//! ([`batch_size`]), and returns one figure per sample: the batch's wall time over its calls.

use std::time::Instant;

/// Calls per batch so that `samples` batches of calls costing `per_call_ns` each fill
/// `budget_s`; at least 1.
pub fn batch_size(per_call_ns: f64, budget_s: f64, samples: usize) -> usize {
    if !(per_call_ns > 0.0) || samples == 0 {
        return 1;
    }
    let per_sample_ns = budget_s * 1e9 / samples as f64;
    (per_sample_ns / per_call_ns).floor().clamp(1.0, 1e9) as usize
}

/// Times `call(i)` (i = 0, 1, 2, … across the whole run, for cycling through inputs) in
/// `samples` batches within about `budget_s`; returns the nanoseconds per call of each batch.
pub fn time_calls_ns(budget_s: f64, samples: usize, mut call: impl FnMut(usize)) -> Vec<f64> {
    // Calibration (also the warm-up): at least 16 calls, for a twentieth of the budget.
    let calibrate_s = budget_s / 20.0;
    let start = Instant::now();
    let mut i = 0usize;
    while i < 16 || start.elapsed().as_secs_f64() < calibrate_s {
        call(i);
        i += 1;
    }
    let per_call_ns = start.elapsed().as_secs_f64() * 1e9 / i as f64;
    let batch = batch_size(per_call_ns, budget_s - calibrate_s, samples);
    (0..samples)
        .map(|_| {
            let t0 = Instant::now();
            for _ in 0..batch {
                call(i);
                i += 1;
            }
            t0.elapsed().as_secs_f64() * 1e9 / batch as f64
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_fill_the_budget() {
        // 100 samples of 1 s / 100 = 10 ms each, of 50 ns calls: 200,000 calls a batch.
        assert_eq!(batch_size(50.0, 1.0, 100), 200_000);
        // A call longer than a sample still runs once per sample.
        assert_eq!(batch_size(1e9, 1.0, 100), 1);
        // An unmeasurable cost (0, NaN) or no samples: one call.
        assert_eq!(batch_size(0.0, 1.0, 100), 1);
        assert_eq!(batch_size(f64::NAN, 1.0, 100), 1);
        assert_eq!(batch_size(50.0, 1.0, 0), 1);
    }

    #[test]
    fn every_call_gets_the_next_index() {
        let mut seen = Vec::new();
        let samples = time_calls_ns(0.002, 3, |i| seen.push(i));
        assert_eq!(samples.len(), 3);
        assert!(samples.iter().all(|ns| *ns >= 0.0));
        assert!(seen.iter().enumerate().all(|(k, &i)| k == i));
    }
}
