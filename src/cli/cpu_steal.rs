//! How much CPU time the hypervisor took away while a benchmark ran ("steal time").
//!
//! On a virtual machine the host may run other guests on the physical cores this one's virtual
//! CPUs were using. The guest kernel counts that time per CPU as *steal* in `/proc/stat`. When it
//! is large, timings say more about the neighbours than about the code: on the 2-CPU cloud VM the
//! figures of docs/PERFORMANCE.md come from, a batch-64 MM-DEGAT train step took 36 ms with no steal and
//! 56 ms with a quarter of the CPUs' time stolen, a minute later. So `mmdegat bench` reports the
//! share of CPU time stolen during its timed reps, and figures taken at a high share should be
//! set aside.
//!
//! Data flow: [`Sample::now`] reads the machine-wide `cpu` line of `/proc/stat` before and after
//! the timed region; [`Sample::steal_share`] is the stolen jiffies over all jiffies between the
//! two. Off Linux, or if the file cannot be read or parsed, the sample is absent and the bench
//! prints `null`: the figure is informative, never a reason to fail.

/// The machine-wide CPU time counters at one moment, in jiffies summed over all CPUs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sample {
    /// Time stolen by the hypervisor.
    steal: u64,
    /// All time: user, nice, system, idle, iowait, irq, softirq and steal.
    total: u64,
}

impl Sample {
    /// The counters now, or `None` where `/proc/stat` is missing or not in the expected format.
    pub fn now() -> Option<Sample> {
        std::fs::read_to_string("/proc/stat").ok().as_deref().and_then(Sample::parse)
    }

    /// Parses the `cpu ` line (the sum over all CPUs) of a `/proc/stat` text. Its first eight
    /// numbers are user, nice, system, idle, iowait, irq, softirq and steal; the guest columns
    /// after them are already counted inside user and nice, so they are left out of the total.
    fn parse(stat: &str) -> Option<Sample> {
        let line = stat.lines().find(|l| l.starts_with("cpu "))?;
        let fields: Vec<u64> =
            line.split_whitespace().skip(1).take(8).map(str::parse).collect::<Result<_, _>>().ok()?;
        if fields.len() < 8 {
            return None;
        }
        Some(Sample { steal: fields[7], total: fields.iter().sum() })
    }

    /// The share (0 to 1) of all CPU time between `self` and the later sample `end` that was
    /// stolen, or `None` if no time passed between them (too short to tell).
    pub fn steal_share(self, end: Sample) -> Option<f64> {
        let total = end.total.checked_sub(self.total)?;
        let steal = end.steal.checked_sub(self.steal)?;
        (total > 0).then(|| steal as f64 / total as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STAT: &str = "cpu  100 5 20 800 3 0 2 70 0 0\n\
                        cpu0 50 5 10 400 1 0 1 33 0 0\n\
                        intr 12345\n";

    #[test]
    fn parses_the_machine_wide_line() {
        assert_eq!(Sample::parse(STAT), Some(Sample { steal: 70, total: 100 + 5 + 20 + 800 + 3 + 2 + 70 }));
    }

    #[test]
    fn rejects_texts_without_a_full_cpu_line() {
        assert_eq!(Sample::parse("cpu0 1 2 3 4 5 6 7 8\n"), None);
        assert_eq!(Sample::parse("cpu  1 2 3\n"), None);
        assert_eq!(Sample::parse("cpu  1 2 x 4 5 6 7 8\n"), None);
        assert_eq!(Sample::parse(""), None);
    }

    #[test]
    fn share_is_the_stolen_part_of_the_elapsed_time() {
        let a = Sample { steal: 10, total: 1000 };
        assert_eq!(a.steal_share(Sample { steal: 60, total: 1200 }), Some(0.25));
        assert_eq!(a.steal_share(Sample { steal: 10, total: 1400 }), Some(0.0));
        // No time passed, or counters went backwards (a different boot): no figure.
        assert_eq!(a.steal_share(a), None);
        assert_eq!(a.steal_share(Sample { steal: 5, total: 900 }), None);
    }

    #[test]
    fn reads_this_machine_where_it_has_proc_stat() {
        if std::path::Path::new("/proc/stat").exists() {
            let s = Sample::now().expect("a Linux /proc/stat has a cpu line");
            assert!(s.steal <= s.total);
        }
    }
}
