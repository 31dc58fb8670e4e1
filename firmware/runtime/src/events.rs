//! The event log: STATUSTEXTs (armed, mode changes, failsafes, filter engaged or released, a
//! refused command and why, a stall) kept in a small ring with a sequence number, so that
//! every link sends each event once, whenever it next flushes, whichever link caused it.

use cbfly_link::messages::Statustext;
use heapless::Deque;

/// Events kept for links that have not sent them yet.
pub const CAPACITY: usize = 16;

/// A link's position in the log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Cursor(u32);

/// The log.
#[derive(Debug, Clone, Default)]
pub struct EventLog {
    ring: Deque<(u32, Statustext), CAPACITY>,
    next: u32,
}

/// A STATUSTEXT's 50-byte text field (longer messages are cut).
pub fn text(msg: &str) -> [u8; 50] {
    let mut t = [0u8; 50];
    let b = msg.as_bytes();
    let n = b.len().min(50);
    t[..n].copy_from_slice(&b[..n]);
    t
}

impl EventLog {
    /// Logs `msg` with MAV_SEVERITY `severity` (the oldest event makes room when full).
    pub fn push(&mut self, severity: u8, msg: &str) {
        if self.ring.is_full() {
            self.ring.pop_front();
        }
        let _ = self.ring.push_back((
            self.next,
            Statustext {
                severity,
                text: text(msg),
                ..Default::default()
            },
        ));
        self.next = self.next.wrapping_add(1);
    }

    /// A cursor past every event logged so far (a link that opens now).
    pub fn end(&self) -> Cursor {
        Cursor(self.next)
    }

    /// Calls `send` with each event after `cursor`, and moves the cursor past them.
    pub fn drain(&self, cursor: &mut Cursor, mut send: impl FnMut(&Statustext)) {
        for (seq, m) in &self.ring {
            if seq.wrapping_sub(cursor.0) < u32::MAX / 2 {
                send(m);
            }
        }
        cursor.0 = self.next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_link_gets_each_event_once() {
        let mut log = EventLog::default();
        let (mut a, mut b) = (log.end(), log.end());
        log.push(6, "armed");
        let mut got = 0;
        log.drain(&mut a, |_| got += 1);
        log.drain(&mut a, |_| got += 1);
        assert_eq!(got, 1);
        log.push(6, "mode: Hold");
        let mut texts = Vec::new();
        log.drain(&mut b, |m| texts.push(m.text));
        assert_eq!(texts.len(), 2);
        assert_eq!(&texts[0][..5], b"armed");
    }

    #[test]
    fn a_slow_link_loses_the_oldest_events_only() {
        let mut log = EventLog::default();
        let mut c = log.end();
        for i in 0..(CAPACITY + 4) {
            log.push(6, if i == CAPACITY + 3 { "last" } else { "x" });
        }
        let mut n = 0;
        let mut last = [0u8; 50];
        log.drain(&mut c, |m| {
            n += 1;
            last = m.text;
        });
        assert_eq!(n, CAPACITY);
        assert_eq!(&last[..4], b"last");
    }
}
