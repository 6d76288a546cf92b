//! The trajectory file sink (DESIGN.md's contract), streamed to disk frame by frame.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use astrodog_sim::{Result, Scenario, Sim, SimError, TrajectoryHeader};

use crate::runner::{EpisodeSummary, FrameSink, StepRecord};

/// Writes `{"format":..., "frames":[...], "summary":{...}}` to a temporary file beside
/// the target and renames it into place on [`TrajectoryWriter::finish`], so a failed
/// run never leaves a half-written file under the requested name.
pub struct TrajectoryWriter {
    out: BufWriter<File>,
    tmp: PathBuf,
    path: PathBuf,
    frames: usize,
}

fn io_err(path: &Path, source: std::io::Error) -> SimError {
    SimError::Write {
        path: path.to_path_buf(),
        source,
    }
}

impl TrajectoryWriter {
    /// Creates the file and writes the header (with the scenario's perturbation).
    pub fn create(path: impl AsRef<Path>, sim: &Sim, scenario: &Scenario) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let tmp = path.with_extension("json.partial");
        let file = File::create(&tmp).map_err(|e| io_err(&tmp, e))?;
        let mut out = BufWriter::new(file);
        let mut header =
            TrajectoryHeader::new(sim.robot(), &scenario.name, sim.config().control_hz);
        header.perturb = Some(&scenario.perturb);
        let h = serde_json::to_string(&header).map_err(|e| SimError::Config(e.to_string()))?;
        // open the header object and leave it open for frames and summary
        write!(out, "{},\"frames\":[", &h[..h.len() - 1]).map_err(|e| io_err(&tmp, e))?;
        Ok(Self {
            out,
            tmp,
            path,
            frames: 0,
        })
    }

    /// Closes the frame list, writes the summary and moves the file into place.
    pub fn finish(mut self, summary: &EpisodeSummary) -> Result<()> {
        let s = serde_json::to_string(summary).map_err(|e| SimError::Config(e.to_string()))?;
        write!(self.out, "],\"summary\":{s}}}").map_err(|e| io_err(&self.tmp, e))?;
        self.out.flush().map_err(|e| io_err(&self.tmp, e))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| io_err(&self.path, e))
    }
}

impl Drop for TrajectoryWriter {
    fn drop(&mut self) {
        // after finish() the temporary name no longer exists; otherwise discard it
        let _ = std::fs::remove_file(&self.tmp);
    }
}

impl FrameSink for TrajectoryWriter {
    fn frame(&mut self, sim: &Sim, rec: &StepRecord<'_>) -> Result<()> {
        if self.frames > 0 {
            self.out.write_all(b",").map_err(|e| io_err(&self.tmp, e))?;
        }
        let r = rec.frame.record(sim.robot(), rec.reward);
        serde_json::to_writer(&mut self.out, &r).map_err(|e| SimError::Config(e.to_string()))?;
        self.frames += 1;
        Ok(())
    }
}
