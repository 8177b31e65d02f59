//! Small measurement helpers shared by `eval`, `bench`, `pipeline` and the
//! CLI's benchmarks: percentiles of samples and this process's memory.

/// The `p`-quantile (0 ≤ p ≤ 1) of ascending `sorted` samples by nearest
/// rank: the sample at index round((n − 1)·p); `None` when there are none.
/// Callers choose what an empty set reads as (NaN in `eval`, 0 in `bench`).
pub fn percentile(sorted: &[f64], p: f64) -> Option<f64> {
    let last = sorted.len().checked_sub(1)?;
    Some(sorted[(last as f64 * p).round() as usize])
}

/// Sorts `v` (total order) and returns its [`percentile`] at `p`.
pub fn sorted_percentile(v: &mut [f64], p: f64) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    percentile(v, p)
}

/// This process's resident set size (MiB), from `/proc/self/status`
/// (`VmRSS`); 0 where there is no procfs.
pub fn rss_mb() -> f64 {
    proc_status_mb("VmRSS:")
}

/// This process's peak resident set size (MiB, `VmHWM`); 0 where there is
/// no procfs.
pub fn peak_rss_mb() -> f64 {
    proc_status_mb("VmHWM:")
}

/// A `/proc/self/status` field given in kB, in MiB (0 where there is no procfs).
fn proc_status_mb(key: &str) -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(key))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        assert_eq!(percentile(&[], 0.5), None);
        assert_eq!(percentile(&[3.0], 0.99), Some(3.0));
        let mut v = vec![4.0, 1.0, 3.0, 2.0];
        // round(3 · 0.5) = 2 (round half away from zero).
        assert_eq!(sorted_percentile(&mut v, 0.5), Some(3.0));
        assert_eq!(percentile(&v, 0.99), Some(4.0));
        assert_eq!(percentile(&v, 0.0), Some(1.0));
    }
}
