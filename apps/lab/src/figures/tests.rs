//! Tests of the figures: every figure is written, degenerate input is survived.

use super::axes::*;
use super::*;

/// A scratch directory unique to this process and test.
fn scratch(test: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("fimrh-figures-{}-{test}", std::process::id()))
}

/// Asserts that `<dir>/<stem>.svg` and `.png` exist and are non-empty.
fn assert_written(dir: &Path, stem: &str) {
    for ext in ["svg", "png"] {
        let path = dir.join(format!("{stem}.{ext}"));
        let len = std::fs::metadata(&path).map_or(0, |m| m.len());
        assert!(len > 0, "{} missing or empty", path.display());
    }
}

/// A spiral climbing from 20 m to 80 m above a 200 m square.
fn spiral(turn: f64) -> Vec<[f64; 3]> {
    (0..30)
        .map(|k| {
            let t = f64::from(k) / 29.0;
            let a = 6.0 * t + turn;
            [
                100.0 + 80.0 * t * a.cos(),
                100.0 + 80.0 * t * a.sin(),
                20.0 + 60.0 * t,
            ]
        })
        .collect()
}

#[test]
fn writes_all_figures() -> Result<()> {
    let dir = scratch("typical");
    let methods = ["FIM receding horizon", "Greedy", "Lawnmower"];
    let truth: Vec<[f64; 3]> = (0..5)
        .map(|i| {
            [
                40.0 * f64::from(i) + 10.0,
                150.0 - 25.0 * f64::from(i),
                2.0 * f64::from(i),
            ]
        })
        .collect();
    let estimate = truth
        .iter()
        .map(|p| [p[0] + 5.0, p[1] - 4.0, p[2] + 1.0])
        .collect();
    let panels: Vec<TrajectoryPanel> = methods
        .iter()
        .zip([0.0, 1.0, 2.0])
        .map(|(m, turn)| TrajectoryPanel {
            method: m.to_string(),
            path: spiral(turn),
            truth: truth.clone(),
            estimate: Vec::clone(&estimate),
        })
        .collect();
    trajectories(
        &dir,
        "traj",
        &panels,
        [[0.0, 200.0], [0.0, 200.0], [0.0, 10.0]],
    )?;

    let series: Vec<CostSeries> = methods
        .iter()
        .zip([0.1, 0.15, 0.2])
        .map(|(m, rate)| {
            let median: Vec<f64> = (0..30)
                .map(|k| 1e3 * (-rate * f64::from(k)).exp())
                .collect();
            CostSeries {
                method: m.to_string(),
                q1: median.iter().map(|v| 0.6 * v).collect(),
                q3: median.iter().map(|v| 1.6 * v).collect(),
                median,
            }
        })
        .collect();
    cost_curves(&dir, "cost", &series)?;

    let per_method: Vec<(String, Vec<f64>)> = methods
        .iter()
        .zip([1.0, 2.0, 3.0])
        .map(|(m, scale)| {
            let values = (0..20).map(|i| scale * (1.0 + f64::from(i % 7))).collect();
            (m.to_string(), values)
        })
        .collect();
    boxplots(&dir, "box", "Location error", "m", &per_method, false)?;
    boxplots(&dir, "box_log", "Location error", "m", &per_method, true)?;

    for stem in ["traj", "cost", "box", "box_log"] {
        assert_written(&dir, stem);
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

#[test]
fn survives_degenerate_input() -> Result<()> {
    let dir = scratch("degenerate");
    let (nan, inf) = (f64::NAN, f64::INFINITY);
    let region = [[0.0, 0.0], [nan, 5.0], [inf, 1.0]];
    trajectories(&dir, "traj_none", &[], region)?;
    let panels = [
        TrajectoryPanel::default(),
        TrajectoryPanel {
            method: "single point".into(),
            path: vec![[1.0, 1.0, 1.0]],
            truth: vec![[1.0, 1.0, 1.0]],
            estimate: vec![[nan, 0.0, 0.0]],
        },
        TrajectoryPanel {
            method: "gaps".into(),
            path: vec![
                [0.0, 0.0, 50.0],
                [nan, 1.0, 50.0],
                [2.0, inf, 60.0],
                [3.0, 3.0, 70.0],
            ],
            truth: vec![],
            estimate: vec![],
        },
        TrajectoryPanel::default(),
    ];
    trajectories(&dir, "traj_odd", &panels, region)?;

    cost_curves(&dir, "cost_none", &[])?;
    let odd = CostSeries {
        method: "odd".into(),
        median: vec![5.0, nan, 0.0, -1.0, 5.0, 5.0, inf],
        q1: vec![4.0],
        q3: vec![],
    };
    let single = CostSeries {
        method: "single".into(),
        median: vec![2.0],
        q1: vec![1.0],
        q3: vec![3.0],
    };
    cost_curves(&dir, "cost_odd", &[odd, single, CostSeries::default()])?;

    boxplots(&dir, "box_none", "Error", "", &[], true)?;
    let per_method = vec![
        ("empty".to_string(), vec![]),
        ("non-finite".to_string(), vec![nan, inf, -inf]),
        ("constant".to_string(), vec![3.0; 20]),
        ("single".to_string(), vec![0.5]),
        ("negative".to_string(), vec![-2.0, 1.0, 4.0]),
    ];
    boxplots(&dir, "box_odd", "Error", "m", &per_method, true)?;

    for stem in [
        "traj_none",
        "traj_odd",
        "cost_none",
        "cost_odd",
        "box_none",
        "box_odd",
    ] {
        assert_written(&dir, stem);
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

#[test]
fn box_stats_follow_tukey() {
    let mut values: Vec<f64> = (1..=9).map(f64::from).collect();
    values.push(100.0);
    values.push(f64::NAN);
    let stats = BoxStats::new(&values);
    let expected = BoxStats {
        q1: 3.25,
        median: 5.5,
        q3: 7.75,
        whiskers: [1.0, 9.0],
        outliers: vec![100.0],
    };
    assert_eq!(stats, Some(expected));
    assert_eq!(BoxStats::new(&[f64::NAN]), None);
}

#[test]
fn runs_split_at_gaps() {
    let items = [None, Some(1), Some(2), None, None, Some(3)];
    assert_eq!(runs(items), vec![vec![1, 2], vec![3]]);
}

#[test]
fn ranges_are_padded_and_finite() {
    assert_eq!(linear_range(None, 0.1), 0.0..1.0);
    assert_eq!(linear_range(Some([2.0, 2.0]), 0.1), 1.8..2.2);
    assert_eq!(linear_range(Some([0.0, 10.0]), 0.1), -1.0..11.0);
    let huge = linear_range(Some([-f64::MAX, f64::MAX]), 0.1);
    assert!(huge.start.is_finite() && huge.end.is_finite());
    let r = log_range(Some([10.0, 10.0]), 0.0);
    assert!(r.start < 10.0 && r.end > 10.0 && r.end / r.start >= 3.9);
}

#[test]
fn a_log_axis_writes_every_tick_in_one_form() {
    use super::axes::log_ticks_over;
    // An axis that reaches 10⁴ writes all its ticks as powers of ten, not "5000" beside "1e4".
    let wide = log_ticks_over(&(1000.0..30000.0));
    let labels: Vec<String> = [1000.0, 5000.0, 10000.0, 20000.0]
        .iter()
        .map(&wide)
        .collect();
    assert_eq!(labels, ["1e3", "5e3", "1e4", "2e4"]);
    // One inside [0.01, 10⁴) writes plain numbers.
    let narrow = log_ticks_over(&(2.0..5000.0));
    let labels: Vec<String> = [2.0, 50.0, 0.5e4].iter().map(&narrow).collect();
    assert_eq!(labels, ["2", "50", "5000"]);
}
