//! An op-level profiler for a [`Tape`](super::Tape): where does a forward or backward pass spend
//! its time? Turn it on with [`Tape::set_profiling`](super::Tape::set_profiling), run passes, then
//! read [`Tape::profile`](super::Tape::profile) (or print [`Profile::table`]).
//!
//! Each entry is keyed by the op's name and its input shapes, e.g. `matmul [64,2048]x[2048,256]`,
//! so the same op at two sizes shows as two rows. Backward time is the time of that node's
//! `backward` call (the one call of the tape's reverse loop). Forward time is the wall time from
//! the previous node being recorded to this one: it is the op's own computation plus whatever
//! the calling layer did in between (building an index vector, say), which is the honest cost of
//! reaching that op. Timing every op adds two clock reads per op, so the profiled pass is
//! slightly slower than an unprofiled one.

use std::collections::HashMap;
use std::fmt::Write;
use std::time::{Duration, Instant};

/// Accumulated timings of one op at one set of input shapes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OpTiming {
    /// The op name and its input shapes.
    pub label: String,
    /// How many times the op was recorded.
    pub calls: u64,
    /// Total forward time.
    pub forward: Duration,
    /// How many times its backward ran.
    pub backward_calls: u64,
    /// Total backward time.
    pub backward: Duration,
}

/// Per-op timings collected by a profiling tape.
#[derive(Debug, Clone, Default)]
pub struct Profile {
    entries: Vec<OpTiming>,
    index: HashMap<String, usize>,
    pub(crate) mark: Option<Instant>,
}

impl Profile {
    fn entry(&mut self, label: String) -> &mut OpTiming {
        let n = self.entries.len();
        let i = *self.index.entry(label.clone()).or_insert(n);
        if i == n {
            self.entries.push(OpTiming { label, ..OpTiming::default() });
        }
        &mut self.entries[i]
    }

    /// Adds one forward call of `label` lasting `d`.
    pub(crate) fn add_forward(&mut self, label: String, d: Duration) {
        let e = self.entry(label);
        e.calls += 1;
        e.forward += d;
    }

    /// Adds one backward call of `label` lasting `d`.
    pub(crate) fn add_backward(&mut self, label: String, d: Duration) {
        let e = self.entry(label);
        e.backward_calls += 1;
        e.backward += d;
    }

    /// The entries, slowest (forward + backward) first.
    pub fn entries(&self) -> Vec<OpTiming> {
        let mut v = self.entries.clone();
        v.sort_by(|a, b| (b.forward + b.backward).cmp(&(a.forward + a.backward)).then(a.label.cmp(&b.label)));
        v
    }

    /// Total forward and backward time over all entries.
    pub fn totals(&self) -> (Duration, Duration) {
        self.entries.iter().fold((Duration::ZERO, Duration::ZERO), |(f, b), e| (f + e.forward, b + e.backward))
    }

    /// A plain-text table of the `top` slowest entries, times divided by `passes` (milliseconds
    /// per pass), with each entry's share of the total.
    pub fn table(&self, passes: u32, top: usize) -> String {
        let passes = passes.max(1) as f64;
        let (tf, tb) = self.totals();
        let total = (tf + tb).as_secs_f64().max(1e-12);
        let ms = |d: Duration| d.as_secs_f64() * 1e3 / passes;
        let mut s = format!(
            "{:>9} {:>9} {:>6} {:>6}  op [input shapes]   (ms per pass; forward total {:.3}, backward total {:.3})\n",
            "fwd ms",
            "bwd ms",
            "share",
            "calls",
            ms(tf),
            ms(tb)
        );
        for e in self.entries().iter().take(top) {
            let share = 100.0 * (e.forward + e.backward).as_secs_f64() / total;
            let calls = e.calls as f64 / passes;
            let _ =
                writeln!(s, "{:>9.3} {:>9.3} {share:>5.1}% {calls:>6.1}  {}", ms(e.forward), ms(e.backward), e.label);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use crate::autodiff::{Tape, Tensor};

    #[test]
    fn profiling_counts_every_op_once_per_pass_and_keys_by_shape() {
        let mut tape = Tape::<f64>::new();
        tape.set_profiling(true);
        for _ in 0..2 {
            tape.reset();
            let a = tape.param(Tensor::zeros(vec![3, 4]));
            let b = tape.param(Tensor::zeros(vec![4, 5]));
            let c = tape.param(Tensor::zeros(vec![5, 2]));
            let ab = tape.matmul(a, b).unwrap();
            let abc = tape.matmul(ab, c).unwrap();
            let s = tape.sum_all(abc);
            tape.backward(s).unwrap();
        }
        let p = tape.profile().expect("profiling is on");
        let labels: Vec<String> = p.entries().iter().map(|e| e.label.clone()).collect();
        assert!(labels.contains(&"matmul [3,4]x[4,5]".to_string()), "{labels:?}");
        assert!(labels.contains(&"matmul [3,5]x[5,2]".to_string()), "{labels:?}");
        for e in p.entries() {
            assert_eq!(e.calls, 2, "{}", e.label);
            assert_eq!(e.backward_calls, 2, "{}", e.label);
        }
        assert_eq!(p.entries().len(), 3, "leaves are not profiled: {labels:?}");
        tape.set_profiling(false);
        assert!(tape.profile().is_none());
    }
}
