//! Per-frame timing statistics: a rolling window for the periodic status
//! line and whole-run latencies in fixed memory for the summary.

use std::time::Instant;

/// Rolling per-frame statistics for the periodic status line.
#[derive(Debug, Default)]
pub(super) struct Window {
    started: Option<Instant>,
    frames: u64,
    ms: Vec<f64>,
}

impl Window {
    pub(super) fn add(&mut self, ms: f64) {
        self.started.get_or_insert_with(Instant::now);
        self.frames += 1;
        self.ms.push(ms);
    }

    /// (fps, p95 ms), and restart.
    pub(super) fn take(&mut self) -> (f64, f64) {
        let secs = self.started.map_or(0.0, |s| s.elapsed().as_secs_f64());
        let fps = if secs > 0.0 {
            self.frames as f64 / secs
        } else {
            0.0
        };
        let p95 = percentile(&mut self.ms, 0.95);
        *self = Window::default();
        (fps, p95)
    }
}

/// Per-frame latencies of a whole run in fixed memory: counts in buckets
/// [`LATENCY_GROWTH`] apart (1 %), from [`LATENCY_FLOOR_MS`] to past an
/// hour, so a run of any length costs the same few KB (keeping every
/// frame's time grew ~9 bytes a frame, forever).
#[derive(Debug, Clone)]
pub(super) struct Latencies {
    count: u64,
    sum: f64,
    buckets: Vec<u64>,
}

const LATENCY_FLOOR_MS: f64 = 0.01;
const LATENCY_GROWTH: f64 = 1.01;
/// 0.01 ms * 1.01^2200 is about 3.2e7 ms: nine hours, beyond any frame.
const LATENCY_BUCKETS: usize = 2200;

impl Default for Latencies {
    fn default() -> Self {
        Latencies {
            count: 0,
            sum: 0.0,
            buckets: vec![0; LATENCY_BUCKETS],
        }
    }
}

impl Latencies {
    fn bucket(ms: f64) -> usize {
        if ms.is_nan() || ms <= LATENCY_FLOOR_MS {
            return 0;
        }
        let i = ((ms / LATENCY_FLOOR_MS).ln() / LATENCY_GROWTH.ln()) as usize;
        i.min(LATENCY_BUCKETS - 1)
    }

    pub(super) fn add(&mut self, ms: f64) {
        self.count += 1;
        self.sum += ms;
        self.buckets[Self::bucket(ms)] += 1;
    }

    pub(super) fn mean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum / self.count as f64
        }
    }

    /// The `q` quantile, to within a bucket (1 %).
    pub(super) fn quantile(&self, q: f64) -> f64 {
        if self.count == 0 {
            return 0.0;
        }
        let rank = ((self.count - 1) as f64 * q).round() as u64;
        let mut seen = 0;
        for (i, &n) in self.buckets.iter().enumerate() {
            seen += n;
            if seen > rank {
                // The bucket's geometric middle.
                return LATENCY_FLOOR_MS * LATENCY_GROWTH.powf(i as f64 + 0.5);
            }
        }
        LATENCY_FLOOR_MS * LATENCY_GROWTH.powf(LATENCY_BUCKETS as f64)
    }
}

fn percentile(values: &mut [f64], q: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(f64::total_cmp);
    let i = ((values.len() as f64 - 1.0) * q).round() as usize;
    values[i.min(values.len() - 1)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latencies_use_fixed_memory_and_quantiles_are_within_a_bucket() {
        let mut l = Latencies::default();
        let mut exact = Vec::new();
        for i in 0..200_000u32 {
            let ms = 20.0 + f64::from(i % 1000) * 0.1;
            l.add(ms);
            exact.push(ms);
        }
        assert_eq!(l.buckets.len(), LATENCY_BUCKETS);
        let want = percentile(&mut exact, 0.95);
        let got = l.quantile(0.95);
        assert!((got / want - 1.0).abs() < 0.011, "{got} vs {want}");
        assert!((l.mean() - 69.95).abs() < 1e-6, "{}", l.mean());
        for odd in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e300] {
            l.add(odd);
        }
        assert_eq!(Latencies::default().quantile(0.95), 0.0);
    }
}
