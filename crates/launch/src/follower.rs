//! Follows `episodes.jsonl` as the learner appends to it, for the progress display: the launcher
//! reads the run's own log instead of asking the learner, so it touches no role's data.

use std::fs::File;
use std::io::{BufRead, BufReader, Seek, SeekFrom};
use std::path::PathBuf;
use std::time::Instant;

use rl::metrics::SolveTracker;
use rundir::run_log::{Progress, ProgressUpdate};
use runfiles::EpisodeLine;

/// Reads the complete lines appended since the last look.
pub(crate) struct Follower {
    path: PathBuf,
    offset: u64,
    partial: String,
    /// The trailing mean, as the learner's own solved test computes it.
    solve: SolveTracker,
    start: Instant,
    budget: u64,
}

impl Follower {
    /// A follower of `path`, a run of `budget` episodes solved at a trailing mean of
    /// `threshold`.
    pub(crate) fn new(path: PathBuf, budget: u64, threshold: Option<f64>) -> Self {
        Self {
            path,
            offset: 0,
            partial: String::new(),
            solve: SolveTracker::new(threshold),
            start: Instant::now(),
            budget,
        }
    }

    /// Reads what was appended and tells `progress` about every new episode.
    pub(crate) fn poll(&mut self, progress: &mut dyn Progress) {
        let Ok(mut file) = File::open(&self.path) else {
            return;
        };
        if file.seek(SeekFrom::Start(self.offset)).is_err() {
            return;
        }
        let mut reader = BufReader::new(file);
        loop {
            let mut line = String::new();
            match reader.read_line(&mut line) {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    self.offset += n as u64;
                    if !line.ends_with('\n') {
                        // A line being written: keep it until it is complete.
                        self.partial.push_str(&line);
                        break;
                    }
                    let full = std::mem::take(&mut self.partial) + &line;
                    if let Ok(e) = serde_json::from_str::<EpisodeLine>(&full) {
                        self.solve.push(e.record.episode_return);
                        progress.update(&ProgressUpdate {
                            episodes: e.record.episode + 1,
                            budget: self.budget,
                            env_steps: e.record.env_steps,
                            trailing_mean: self.solve.trailing_mean(),
                            wall_s: self.start.elapsed().as_secs_f64(),
                            solved_at: self.solve.solved_at(),
                        });
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[derive(Default)]
    struct Seen(Vec<ProgressUpdate>);

    impl Progress for Seen {
        fn update(&mut self, u: &ProgressUpdate) {
            self.0.push(*u);
        }
    }

    fn line(episode: u64, ret: f32) -> String {
        format!(
            "{{\"actor\":0,\"episode\":{episode},\"return\":{ret},\"length\":3,\"env_steps\":{},\"params_version\":0,\"wall_s\":0.1}}\n",
            (episode + 1) * 3
        )
    }

    #[test]
    fn the_follower_reads_complete_lines_only_and_keeps_its_place() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("episodes.jsonl");
        let mut file = File::create(&path).expect("create");
        let mut follower = Follower::new(path.clone(), 4, Some(475.0));
        let mut seen = Seen::default();
        follower.poll(&mut seen);
        assert!(seen.0.is_empty());
        let (first, second) = (line(0, 10.0), line(1, 20.0));
        let (head, tail) = second.split_at(20);
        write!(file, "{first}{head}").expect("write");
        follower.poll(&mut seen);
        assert_eq!(seen.0.len(), 1, "the half-written line waits");
        write!(file, "{tail}").expect("write");
        follower.poll(&mut seen);
        assert_eq!(seen.0.len(), 2);
        let last = seen.0[1];
        assert_eq!((last.episodes, last.budget, last.env_steps), (2, 4, 6));
        assert_eq!(last.trailing_mean, 15.0);
        follower.poll(&mut seen);
        assert_eq!(seen.0.len(), 2, "nothing read twice");
    }
}
