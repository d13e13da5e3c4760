//! Real-time pacing, for every 1 ms clock of hipponav (spiking-core's tick
//! thread, the in-process `hipponav run --clock realtime`, the bench's floor):
//! how a thread waits for a tick's deadline, and how lateness is kept (a
//! fixed-size histogram, so a day-long run does not grow a vector of 86 million
//! samples, and a report does not sort one on the tick thread).
use std::time::{Duration, Instant};

/// The last stretch before a deadline is polled (yield loop), not slept: a
/// kernel wake-up is tens of µs late on a VM, a yield loop a few µs.
pub const DEADLINE_SPIN: Duration = Duration::from_micros(200);

/// Values below this are kept exactly (1 µs resolution for lateness in µs).
const EXACT: u64 = 1024;
/// Above [`EXACT`]: buckets per power of two (a bucket spans ≤ 1/32 of its value).
const SUB_BITS: u32 = 5;
const SUB: u64 = 1 << SUB_BITS;
const OCTAVES: usize = (64 - EXACT.trailing_zeros()) as usize;
const BUCKETS: usize = EXACT as usize + OCTAVES * SUB as usize;

/// A latency histogram: exact below 1024, within 1/32 of the value above (a
/// quantile there is reported as its bucket's upper end, never lower than the
/// truth); the maximum is exact. 22 KB whatever the number of samples.
#[derive(Clone)]
pub struct Lateness {
    counts: Box<[u64]>,
    n: u64,
    max: u64,
}

impl Default for Lateness {
    fn default() -> Self {
        Lateness {
            counts: vec![0; BUCKETS].into_boxed_slice(),
            n: 0,
            max: 0,
        }
    }
}

fn bucket(v: u64) -> usize {
    if v < EXACT {
        return v as usize;
    }
    let octave = 63 - v.leading_zeros(); // ≥ 10
    let sub = (v >> (octave - SUB_BITS)) & (SUB - 1);
    EXACT as usize + (octave - EXACT.trailing_zeros()) as usize * SUB as usize + sub as usize
}

/// The largest value that falls in bucket `i`.
fn upper(i: usize) -> u64 {
    if i < EXACT as usize {
        return i as u64;
    }
    let j = i - EXACT as usize;
    let octave = EXACT.trailing_zeros() + (j / SUB as usize) as u32;
    let sub = (j % SUB as usize) as u64;
    // ((SUB + sub + 1) << (octave - SUB_BITS)) - 1, without overflow at the top.
    ((SUB + sub) << (octave - SUB_BITS)) + ((1u64 << (octave - SUB_BITS)) - 1)
}

impl Lateness {
    pub fn record(&mut self, v: u64) {
        self.counts[bucket(v)] += 1;
        self.n += 1;
        self.max = self.max.max(v);
    }

    pub fn count(&self) -> u64 {
        self.n
    }

    pub fn max(&self) -> u64 {
        self.max
    }

    /// The sample of rank round((n-1)·q) in ascending order (0 when empty).
    pub fn quantile(&self, q: f64) -> u64 {
        if self.n == 0 {
            return 0;
        }
        let rank = ((self.n - 1) as f64 * q.clamp(0.0, 1.0)).round() as u64;
        let mut seen = 0u64;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen > rank {
                return upper(i).min(self.max);
            }
        }
        self.max
    }

    /// How many samples were at least `v` (exact when `v` < 1024 or a bucket's lower end).
    pub fn at_least(&self, v: u64) -> u64 {
        self.counts[bucket(v)..].iter().sum()
    }
}

/// Waits until `due`: sleeps until `spin` before it, then yields. Returns the
/// longest one step took beyond what it asked for (a late wake-up, or the CPU
/// given to someone else between two looks).
pub fn sleep_until(due: Instant, spin: Duration) -> Duration {
    let mut overrun = Duration::ZERO;
    loop {
        let now = Instant::now();
        if now >= due {
            return overrun;
        }
        let left = due - now;
        let asked = if left > spin {
            std::thread::sleep(left - spin);
            left - spin
        } else {
            std::thread::yield_now();
            Duration::ZERO
        };
        overrun = overrun.max(now.elapsed().saturating_sub(asked));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wait_ends_at_its_deadline_not_before() {
        for spin in [Duration::ZERO, DEADLINE_SPIN, Duration::from_millis(5)] {
            let due = Instant::now() + Duration::from_millis(3);
            sleep_until(due, spin);
            assert!(Instant::now() >= due);
        }
    }

    #[test]
    fn quantiles_are_exact_below_1024_and_within_a_bucket_above() {
        let mut l = Lateness::default();
        for v in 0..1000u64 {
            l.record(v);
        }
        assert_eq!(l.quantile(0.5), 500); // rank round(999·0.5) = 500
        assert_eq!(l.quantile(0.99), 989);
        assert_eq!(l.quantile(0.0), 0);
        assert_eq!(l.max(), 999);
        assert_eq!(l.at_least(990), 10);
        // Above 1024 a quantile is its bucket's upper end: ≥ the truth, within 1/32.
        for v in [1024u64, 1500, 3102, 9_300, 1 << 40, u64::MAX] {
            let mut h = Lateness::default();
            h.record(v);
            h.record(v);
            assert_eq!(h.quantile(0.5), v, "max clips the bucket's end");
            let b = bucket(v);
            assert!(
                upper(b) >= v && (upper(b) - v) as f64 <= v as f64 / 32.0,
                "{v}"
            );
            assert!(
                b == 0 || upper(b - 1) < v,
                "{v} is in the first bucket that holds it"
            );
        }
        let mut h = Lateness::default();
        h.record(1500);
        h.record(5000);
        let q = h.quantile(0.0);
        assert!((1500..=1500 + 1500 / 32).contains(&q), "{q}");
        assert_eq!(upper(BUCKETS - 1), u64::MAX);
    }
}
