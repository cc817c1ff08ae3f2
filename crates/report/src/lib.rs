//! From episode logs to the chapter's Table 10.6, statistics across seeds and learning curves.
//!
//! - [`metrics`]: mean/max reward, the smoothed learning curve, rise and settling time, median,
//!   IQM, bootstrap intervals;
//! - [`plot`]: figures like the chapter's 10.7 (value-based) and 10.8 (policy-based) as SVG and PNG.
//!
//! A report reads run directories (`summary.json` + `episodes.jsonl`), groups them by
//! (algorithm, preset, hidden), and writes `table.csv`, `table.md`, `curves.csv` and the figures.
//! It knows the file formats, not the code that wrote them.

pub mod episode;
mod figures;
mod groups;
mod load;
pub mod metrics;
pub mod plot;
mod table;

use std::fs;
use std::path::{Path, PathBuf};

use anyhow::Context;

pub use crate::figures::figures;
pub use crate::groups::{ALGOS, GroupReport, group_report, group_runs, paper_name, return_floor};
pub use crate::load::{LoadedRun, load_run};
pub use crate::table::{PAPER_TABLE, curves_csv, table_csv, table_md};

/// Writes every report file for `groups` into `out`; returns the paths written.
pub fn write_report(groups: &[GroupReport], out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut written = Vec::new();
    let mut put = |name: &str, bytes: &[u8]| -> anyhow::Result<()> {
        let path = out.join(name);
        fs::write(&path, bytes).with_context(|| format!("cannot write {}", path.display()))?;
        written.push(path);
        Ok(())
    };
    put("table.csv", table_csv(groups).as_bytes())?;
    put("table.md", table_md(groups).as_bytes())?;
    put("curves.csv", curves_csv(groups).as_bytes())?;
    for (stem, chart) in figures(groups) {
        put(&format!("{stem}.svg"), plot::render_svg(&chart).as_bytes())?;
        put(&format!("{stem}.png"), &plot::render_png(&chart)?)?;
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::DEFAULT_BAND;

    fn run(algo: &str, hidden: usize, seed: u64, returns: Vec<f64>) -> LoadedRun {
        LoadedRun {
            dir: PathBuf::from(format!("{algo}-{seed}")),
            env: envs::EnvKind::CartPole,
            algo: algo.to_owned(),
            preset: "paper".to_owned(),
            hidden,
            seed,
            solved_episode: None,
            solved_env_steps: None,
            solved_wall_s: None,
            eval_return_mean: Some(500.0),
            best_eval_return_mean: None,
            stop_on_eval: None,
            evaluations: Vec::new(),
            env_steps: returns.iter().sum::<f64>() as u64,
            returns,
            stopped_early: false,
            until_solved: false,
            setup_hash: format!("{algo}-{hidden}"),
            backend: "local".to_owned(),
        }
    }

    fn ramp(episodes: usize) -> Vec<f64> {
        (0..episodes).map(|i| (i as f64 * 5.0).min(500.0)).collect()
    }

    #[test]
    fn runs_that_cannot_make_one_row_are_refused_by_name() {
        let refused = |runs: Vec<LoadedRun>| {
            format!(
                "{:#}",
                group_runs(&runs, DEFAULT_BAND).expect_err("refused")
            )
        };
        // It averaged the first 79 episodes of both.
        let short = LoadedRun {
            stopped_early: true,
            ..run("ddqn", 32, 1, ramp(79))
        };
        let err = refused(vec![run("ddqn", 32, 0, ramp(500)), short]);
        assert!(
            err.contains("different lengths")
                && err.contains("ddqn-0 (500 episodes)")
                && err.contains("ddqn-1 (79 episodes, interrupted)"),
            "{err}"
        );
        let solved = LoadedRun {
            until_solved: true,
            ..run("ddqn", 32, 1, ramp(120))
        };
        let err = refused(vec![run("ddqn", 32, 0, ramp(500)), solved]);
        assert!(
            err.contains("stopped when solved (--until-solved)"),
            "{err}"
        );
        // One seed on both backends is not two seeds.
        let other_backend = LoadedRun {
            backend: "distributed".to_owned(),
            dir: PathBuf::from("ddqn-0-distributed"),
            ..run("ddqn", 32, 0, ramp(500))
        };
        let err = refused(vec![run("ddqn", 32, 0, ramp(500)), other_backend]);
        assert!(
            err.contains("seed 0 appears 2 times")
                && err.contains("ddqn-0 (local backend)")
                && err.contains("ddqn-0-distributed (distributed backend)"),
            "{err}"
        );
        let other_config = LoadedRun {
            setup_hash: "another".to_owned(),
            ..run("ddqn", 32, 1, ramp(500))
        };
        let err = refused(vec![run("ddqn", 32, 0, ramp(500)), other_config]);
        assert!(
            err.contains("different configs") && err.contains("setup another"),
            "{err}"
        );
        // A summary that predates the setup hash is not refused for it.
        let old = LoadedRun {
            setup_hash: String::new(),
            ..run("ddqn", 32, 1, ramp(500))
        };
        assert!(group_runs(&[run("ddqn", 32, 0, ramp(500)), old], DEFAULT_BAND).is_ok());
    }

    #[test]
    fn another_env_gets_its_own_rows_figures_and_axis() {
        // An Acrobot run climbing from -500 to -100, beside a CartPole run of the same algorithm.
        let climb: Vec<f64> = (0..200)
            .map(|i| (-500.0 + 4.0 * i as f64).min(-100.0))
            .collect();
        let acrobot = LoadedRun {
            env: envs::EnvKind::Acrobot,
            ..run("dqn", 32, 0, climb)
        };
        let runs = vec![run("dqn", 32, 0, ramp(500)), acrobot];
        let groups = group_runs(&runs, DEFAULT_BAND).expect("two rows, one per env");
        assert_eq!(groups.len(), 2);
        let g = groups
            .iter()
            .find(|g| g.env == envs::EnvKind::Acrobot)
            .expect("the Acrobot row");
        // Measured from the floor of -500: 10 % is -460 (episode 10), 90 % is -140 (episode 90).
        assert_eq!(g.rise_time, Some(80));
        assert!(!g.follows_the_chapter);
        let md = table_md(&groups);
        assert!(
            md.contains("| DQN (Acrobot-v1) | 32 | paper | 1 | – / "),
            "{md}"
        );
        assert!(table_csv(&groups).contains("\nacrobot,dqn,paper,32,1,200,"));
        let figs = figures(&groups);
        let (stem, chart) = figs
            .iter()
            .find(|(stem, _)| stem.ends_with("_acrobot"))
            .expect("an Acrobot figure");
        assert_eq!(stem, "fig_10_7_value_based_paper_acrobot");
        assert_eq!((chart.y_min, chart.y_max), (-500.0, 0.0));
        assert_eq!(chart.reference.as_ref().map(|r| r.0), Some(-100.0));
        assert!(chart.title.starts_with("Acrobot-v1: "), "{}", chart.title);
    }

    #[test]
    fn groups_tables_and_figures() {
        let runs = vec![
            run("ddqn", 32, 0, ramp(500)),
            run("ddqn", 32, 1, ramp(500)),
            run("a2c", 64, 0, vec![20.0; 200]),
        ];
        let groups = group_runs(&runs, DEFAULT_BAND).expect("groups");
        assert_eq!(groups.len(), 2);
        assert_eq!(groups[0].algo, "ddqn", "chapter order: DDQN before A2C");
        assert_eq!(groups[0].seeds, 2);
        assert_eq!(groups[0].max_reward, 500.0);
        let csv = table_csv(&groups);
        assert_eq!(csv.lines().count(), 3);
        let fields = |line: &str| line.split(',').count();
        assert!(csv.lines().all(|l| fields(l) == 20), "{csv}");
        // Two identical runs: every interval is the one value.
        assert!(
            csv.lines().nth(1).expect("row").ends_with(&format!(
                "{0:.2},{0:.2},{0:.2},{0:.2},{0:.2}",
                groups[0].mean_reward
            )),
            "{csv}"
        );
        assert!(
            csv.lines()
                .nth(1)
                .expect("row")
                .starts_with("cartpole,ddqn,paper,32,2,500,")
        );
        let md = table_md(&groups);
        assert!(md.contains("| DDQN | 32 | paper | 2 | 207.12 / "), "{md}");
        // A 200-episode run is not the chapter's protocol: no chapter numbers beside it.
        assert!(md.contains("| A2C | 64 | paper | 1 | – / 20.00 |"), "{md}");
        assert!(
            md.contains("Not beside the chapter's numbers (its protocol is CartPole, 500 episodes, no early stop): A2C hidden 64 (200 episodes)."),
            "{md}"
        );
        let figs = figures(&groups);
        assert_eq!(figs.len(), 2);
        // One seed is "1 seed"; every figure marks the solved threshold and names the hidden size.
        assert!(
            figs[1].1.title.contains("mean of 1 seed (band"),
            "{}",
            figs[1].1.title
        );
        assert!(
            figs[0].1.title.contains("mean of 2 seeds"),
            "{}",
            figs[0].1.title
        );
        for (_, chart) in &figs {
            assert_eq!(chart.reference.as_ref().map(|r| r.0), Some(475.0));
            assert!(chart.y_label.contains("10-episode trailing mean"));
            assert!(chart.series[0].label.contains(", hidden "));
        }
        let dir = tempfile::tempdir().expect("tempdir");
        let written = write_report(&groups, dir.path()).expect("written");
        assert_eq!(written.len(), 3 + 4);
    }
}
