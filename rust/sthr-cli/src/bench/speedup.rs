//! Speed-up at equal error: each method's runs reduced to their Pareto front (`front`), the time a
//! front needs for an error by log-log interpolation (`time_at`), and the table of speed-ups over
//! frame-by-frame (printed and speedups.csv).

use super::report::Row;
use std::fmt::Write as _;

/// The runs of one method on their Pareto front: time increasing, error strictly decreasing.
pub(super) fn front(rows: &[&Row], metric: &str) -> Vec<(f64, f64)> {
    let mut pts: Vec<(f64, f64)> = rows
        .iter()
        .filter_map(|r| r.metric(metric).map(|e| (r.time_s, e)))
        .filter(|(t, e)| *t > 0.0 && *e > 0.0 && e.is_finite())
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<(f64, f64)> = Vec::new();
    for p in pts {
        if out.last().is_none_or(|l| p.1 < l.1) {
            out.push(p);
        }
    }
    out
}

/// Time to reach `error` on a front, interpolated linearly in log(time)–log(error); None outside
/// the front's error range (no extrapolation).
pub(super) fn time_at(front: &[(f64, f64)], error: f64) -> Option<f64> {
    for w in front.windows(2) {
        let ((t0, e0), (t1, e1)) = (w[0], w[1]);
        if error <= e0 && error >= e1 {
            let s = (error.ln() - e0.ln()) / (e1.ln() - e0.ln());
            return Some((t0.ln() + s * (t1.ln() - t0.ln())).exp());
        }
    }
    match front {
        [(t, e)] if (*e - error).abs() <= 1e-12 * e.abs() => Some(*t),
        _ => None,
    }
}

/// The speed-ups of every other method over `fbf` at the errors of the baseline's front: a
/// table on standard output and rows of speedups.csv (nothing without `fbf` runs).
pub(super) fn speedup_table(scene: &str, rows: &[Row], metric: &str, out: &mut String) {
    let methods: Vec<String> = {
        let mut m: Vec<String> = Vec::new();
        for r in rows {
            if !m.contains(&r.method) {
                m.push(r.method.clone());
            }
        }
        m
    };
    let Some(base) = methods.iter().find(|m| *m == "fbf") else {
        return;
    };
    let base_rows: Vec<&Row> = rows.iter().filter(|r| &r.method == base).collect();
    let others: Vec<&String> = methods.iter().filter(|m| *m != base).collect();
    let fronts: Vec<Vec<(f64, f64)>> = others
        .iter()
        .map(|m| {
            let rs: Vec<&Row> = rows.iter().filter(|r| &r.method == *m).collect();
            front(&rs, metric)
        })
        .collect();
    println!("   speed-up over frame-by-frame at equal {metric} (log-log interpolation of time against error):");
    let mut head = format!("   {:>10} {:>10}", "error", "fbf time");
    for m in &others {
        let _ = write!(head, " {:>10} {:>8}", format!("{m} time"), "speed-up");
    }
    println!("{head}");
    for (t_base, e) in front(&base_rows, metric) {
        let mut line = format!("   {e:>10.4} {t_base:>9.2}s");
        for (m, fr) in others.iter().zip(&fronts) {
            match time_at(fr, e) {
                Some(t) => {
                    let _ = write!(line, " {t:>9.2}s {:>7.2}×", t_base / t);
                    let _ = writeln!(
                        out,
                        "{scene},{metric},{e:.6e},{base},{t_base:.4},{m},{t:.4},{:.4},false",
                        t_base / t
                    );
                }
                None => match fr.first() {
                    // Even the method's fastest run is more accurate than `e`: the speed-up is at
                    // least the ratio to that run's time.
                    Some(&(t, e0)) if e0 <= e => {
                        let _ = write!(line, " {t:>9.2}s {:>7}", format!("≥{:.1}×", t_base / t));
                        let _ = writeln!(
                            out,
                            "{scene},{metric},{e:.6e},{base},{t_base:.4},{m},{t:.4},{:.4},true",
                            t_base / t
                        );
                    }
                    _ => {
                        let _ = write!(line, " {:>10} {:>8}", "–", "–");
                        let _ = writeln!(out, "{scene},{metric},{e:.6e},{base},{t_base:.4},{m},,,");
                    }
                },
            }
        }
        println!("{line}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::metrics::ErrorStats;

    /// Runs of (method, time, grid L2 mean).
    fn runs(list: &[(&str, f64, f64)]) -> Vec<Row> {
        list.iter()
            .map(|&(method, t, e)| Row {
                method: method.into(),
                time_s: t,
                grid: ErrorStats {
                    l2_mean: e,
                    ..ErrorStats::default()
                },
                ..Row::default()
            })
            .collect()
    }

    #[test]
    fn interpolation_in_log_space() {
        let fr = [(1.0, 0.1), (10.0, 0.01)];
        let t = time_at(&fr, 0.1f64.sqrt() * 0.1).unwrap_or(0.0);
        assert!((t - 10f64.sqrt()).abs() < 1e-9, "{t}");
        assert!(time_at(&fr, 0.2).is_none());
        assert!(time_at(&fr, 0.001).is_none());
    }

    #[test]
    fn front_drops_dominated_runs() {
        let rows = runs(&[("m2", 1.0, 0.1), ("m2", 2.0, 0.2), ("m2", 3.0, 0.05)]);
        let refs: Vec<&Row> = rows.iter().collect();
        assert_eq!(front(&refs, "grid_l2_mean"), vec![(1.0, 0.1), (3.0, 0.05)]);
    }

    #[test]
    fn front_sorts_by_time_and_keeps_strictly_falling_finite_errors() {
        // By time: (0, 0.01) has no time, (0.5, ∞) no finite error (it would head the front and
        // let every later run in), (1, 0.1) is first, (2, 0.1) does not lower the error, (3, 0.05)
        // does, (4, 0) has no error, (5, NaN) no finite one, (6, 0.02) lowers it again.
        let rows = runs(&[
            ("m2", 3.0, 0.05),
            ("m2", 6.0, 0.02),
            ("m2", 2.0, 0.1),
            ("m2", 1.0, 0.1),
            ("m2", 0.0, 0.01),
            ("m2", 4.0, 0.0),
            ("m2", 5.0, f64::NAN),
            ("m2", 0.5, f64::INFINITY),
        ]);
        let refs: Vec<&Row> = rows.iter().collect();
        assert_eq!(
            front(&refs, "grid_l2_mean"),
            vec![(1.0, 0.1), (3.0, 0.05), (6.0, 0.02)]
        );
        // Another metric reads another column (all zero here: no front); an unknown one, none.
        assert!(front(&refs, "grid_l1_mean").is_empty());
        assert!(front(&refs, "no_such_metric").is_empty());
    }

    #[test]
    fn time_at_interpolates_each_segment_and_does_not_extrapolate() {
        let fr = [(1.0, 0.1), (4.0, 0.025), (16.0, 0.0125)];
        let close = |got: Option<f64>, want: f64| {
            assert!(
                got.is_some_and(|t| (t - want).abs() < 1e-12),
                "{got:?} vs {want}"
            );
        };
        // First segment, error 0.05: s = ln(0.05/0.1) / ln(0.025/0.1) = ln ½ / ln ¼ = ½,
        // t = exp(ln 1 + ½·(ln 4 − ln 1)) = √4 = 2.
        close(time_at(&fr, 0.05), 2.0);
        // The shared end point 0.025: s = 1 on the first segment, t = 4.
        close(time_at(&fr, 0.025), 4.0);
        // Second segment, error 0.0125·√2: s = ln(√2/2) / ln ½ = ½, t = exp(ln 4 + ½·ln 4) = 8.
        close(time_at(&fr, 0.0125 * 2f64.sqrt()), 8.0);
        // The ends of the range are reached exactly; beyond them, nothing.
        close(time_at(&fr, 0.1), 1.0);
        close(time_at(&fr, 0.0125), 16.0);
        assert_eq!(time_at(&fr, 0.11), None);
        assert_eq!(time_at(&fr, 0.012), None);
        // A front of one run answers its own error only; an empty front nothing.
        assert_eq!(time_at(&[(3.0, 0.05)], 0.05), Some(3.0));
        assert_eq!(time_at(&[(3.0, 0.05)], 0.04), None);
        assert_eq!(time_at(&[], 0.05), None);
    }

    #[test]
    fn speedup_table_rows_interpolated_at_least_and_unreached() {
        // fbf front: (10 s, 0.1), (50 s, 0.025), (100 s, 0.01); m2 front: (1 s, 0.05), (4 s, 0.0125).
        // At 0.1, above m2's range, but m2's fastest run (1 s, 0.05) is better: at least 10/1 = 10×.
        // At 0.025: s = ln(0.025/0.05) / ln(0.0125/0.05) = ½, t = exp(½·ln 4) = 2 s, 50/2 = 25×.
        // At 0.01, below m2's range: no speed-up.
        let rows = runs(&[
            ("fbf", 10.0, 0.1),
            ("m2", 1.0, 0.05),
            ("fbf", 50.0, 0.025),
            ("m2", 4.0, 0.0125),
            ("fbf", 100.0, 0.01),
        ]);
        let mut out = String::new();
        speedup_table("s", &rows, "grid_l2_mean", &mut out);
        assert_eq!(
            out,
            "s,grid_l2_mean,1.000000e-1,fbf,10.0000,m2,1.0000,10.0000,true\n\
             s,grid_l2_mean,2.500000e-2,fbf,50.0000,m2,2.0000,25.0000,false\n\
             s,grid_l2_mean,1.000000e-2,fbf,100.0000,m2,,,\n"
        );
        // Without frame-by-frame runs there is no table.
        let mut none = String::new();
        speedup_table("s", &rows[1..2], "grid_l2_mean", &mut none);
        assert!(none.is_empty());
    }
}
