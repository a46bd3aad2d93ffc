//! The steps of an xtask command with their times, printed as they end and once more as a
//! table at the end (also when a step failed), so a slow CI run shows where it went.

use std::time::Instant;

/// One finished (or failed) step.
struct Step {
    name: String,
    secs: f64,
    ok: bool,
}

/// The steps run so far, in order.
#[derive(Default)]
pub struct Steps {
    done: Vec<Step>,
}

impl Steps {
    /// Runs `f` as the step `name`, printing its start and its end with its time.
    pub fn run<T>(
        &mut self,
        name: &str,
        f: impl FnOnce() -> Result<T, String>,
    ) -> Result<T, String> {
        println!("\n[xtask] ==== {name} ====");
        let started = Instant::now();
        let result = f();
        let secs = started.elapsed().as_secs_f64();
        let ok = result.is_ok();
        let verdict = if ok { "ok" } else { "FAILED" };
        println!("[xtask] ==== {name}: {verdict} in {secs:.1} s ====");
        self.done.push(Step {
            name: name.to_string(),
            secs,
            ok,
        });
        result
    }

    /// The table of every step's time and the total.
    pub fn summary(&self) -> String {
        let width = self.done.iter().map(|s| s.name.len()).max().unwrap_or(0);
        let mut out = String::from("[xtask] step times:\n");
        for s in &self.done {
            let mark = if s.ok { "" } else { "  FAILED" };
            out.push_str(&format!(
                "[xtask]   {:<width$}  {:>7.1} s{mark}\n",
                s.name, s.secs
            ));
        }
        let total: f64 = self.done.iter().map(|s| s.secs).sum();
        out.push_str(&format!("[xtask]   {:<width$}  {total:>7.1} s\n", "total"));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_lists_every_step_with_its_verdict_and_the_total() {
        let mut steps = Steps::default();
        assert_eq!(steps.run("first", || Ok(1)), Ok(1));
        assert!(
            steps
                .run("second", || Err::<(), _>("no".to_string()))
                .is_err()
        );
        let table = steps.summary();
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 4, "{table}");
        assert!(lines[1].contains("first") && !lines[1].contains("FAILED"));
        assert!(lines[2].contains("second") && lines[2].ends_with("FAILED"));
        assert!(lines[3].contains("total"));
    }
}
