//! The trajectory `cbfly-sim sitl` keeps of a flight of any length, in bounded memory.
//!
//! It keeps one record every `every` ticks (at first the scenario's trajectory.csv rate, 100 Hz
//! for the bundled scenarios), so trajectory.csv and the picture cover the whole flight. When
//! [`History::CAPACITY`] records are held, every other one is dropped and `every` doubles:
//! the spacing stays uniform, and the memory never exceeds `CAPACITY` records (about 26 MB).
//! With 100 Hz records that is the first 11 minutes at 100 Hz, a one-hour flight at 12.5 Hz.
//! The summary is not computed from these records but from every tick, as it is flown
//! ([`crate::summary::Accumulator`]).

use crate::closed_loop::Record;

/// Decimated records (module header).
#[derive(Debug, Clone)]
pub struct History {
    every: u64,
    capacity: usize,
    seen: u64,
    records: Vec<Record>,
}

impl History {
    /// At most this many records are held.
    pub const CAPACITY: usize = 1 << 16;

    /// Keeps a record every `every` ticks (0 is read as 1), at most [`Self::CAPACITY`].
    pub fn new(every: usize) -> Self {
        Self::with_capacity(every, Self::CAPACITY)
    }

    /// As [`Self::new`] with at most `capacity` records (rounded up to an even number ≥ 2).
    pub fn with_capacity(every: usize, capacity: usize) -> Self {
        Self {
            every: every.max(1) as u64,
            capacity: capacity.max(2).next_multiple_of(2),
            seen: 0,
            records: Vec::new(),
        }
    }

    /// Offers the next tick's record; kept if it falls on the current spacing.
    pub fn push(&mut self, r: Record) {
        let tick = self.seen;
        self.seen += 1;
        if !tick.is_multiple_of(self.every) {
            return;
        }
        if self.records.len() == self.capacity {
            let mut i = 0;
            self.records.retain(|_| {
                i += 1;
                i % 2 == 1
            });
            self.every *= 2;
            // The records held were ticks 0, e, 2e, …, (capacity − 1)e; this one, capacity·e,
            // is a multiple of 2e because the capacity is even.
        }
        self.records.push(r);
    }

    /// Ticks between the records held now.
    pub fn every(&self) -> u64 {
        self.every
    }

    /// The records held, oldest first.
    pub fn records(&self) -> &[Record] {
        &self.records
    }

    /// Ticks offered so far.
    pub fn ticks(&self) -> u64 {
        self.seen
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t: u64) -> Record {
        Record {
            t_s: t as f64,
            ..Record::default()
        }
    }

    #[test]
    fn keeps_every_nth_and_halves_when_full() {
        let mut h = History::with_capacity(10, 8);
        for t in 0..80 {
            h.push(at(t));
        }
        let times: Vec<f64> = h.records().iter().map(|r| r.t_s).collect();
        assert_eq!(times, [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0]);
        // Full: the next kept tick halves the history.
        for t in 80..160 {
            h.push(at(t));
        }
        let times: Vec<f64> = h.records().iter().map(|r| r.t_s).collect();
        assert_eq!(times, [0.0, 20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 140.0]);
        assert_eq!(h.every(), 20);
        for t in 160..10_000 {
            h.push(at(t));
            assert!(h.records().len() <= 8);
        }
        // Uniform spacing over the whole flight.
        let r = h.records();
        let step = r[1].t_s - r[0].t_s;
        assert!(r.windows(2).all(|w| w[1].t_s - w[0].t_s == step));
        assert!(r.last().unwrap().t_s > 9_000.0 - step);
        assert_eq!(h.ticks(), 10_000);
    }
}
