//! A stream's samples arriving in chunks (as `ScoreStream` receives them): each chunk is
//! checked whole before any of it reaches the estimator, so a bad value leaves the stream's
//! state as it was.

use dyad_kit::Error;

use super::{Estimator, StreamConfig, Update};

/// Most samples per chunk (a chunk is one gRPC message: 64 Ki samples of 4 channels is
/// 2 MiB, under the platform's message limit).
pub const MAX_CHUNK_SAMPLES: usize = 65_536;

/// One chunk of a stream: forces and optional masks, as long as `fx`. An empty mask means
/// every sample of the chunk passes that mask (lifted, not green).
#[derive(Debug, Clone, Copy)]
pub struct Chunk<'a> {
    pub fx: &'a [f64],
    pub fy: &'a [f64],
    pub lifted: &'a [f64],
    pub green: &'a [f64],
}

/// A streaming session: the estimator and the checks of its input.
#[derive(Debug, Clone)]
pub struct Session {
    estimator: Estimator,
}

impl Session {
    pub fn new(cfg: StreamConfig) -> Result<Session, Error> {
        Ok(Session {
            estimator: Estimator::new(cfg)?,
        })
    }

    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// Checks a chunk, naming the field, index and value of the first bad one.
    pub fn check(&self, c: &Chunk<'_>) -> Result<(), Error> {
        let n = c.fx.len();
        if n > MAX_CHUNK_SAMPLES {
            return Err(Error::invalid(
                "samples.fx",
                format!("{n} samples"),
                &format!("at most {MAX_CHUNK_SAMPLES} samples per message"),
            ));
        }
        let first = self.estimator.samples();
        for (name, v) in [("fy", c.fy), ("lifted", c.lifted), ("green", c.green)] {
            let optional = name != "fy";
            if v.len() != n && !(optional && v.is_empty()) {
                return Err(Error::invalid(
                    &format!("samples.{name}"),
                    format!("{} samples", v.len()),
                    &format!(
                        "must have as many samples as fx ({n}){}",
                        if optional { " or none" } else { "" }
                    ),
                ));
            }
        }
        for (name, v) in [("fx", c.fx), ("fy", c.fy)] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(Error::invalid(
                    &format!("samples.{name}[{i}]"),
                    v[i],
                    &format!("must be finite (sample {} of the stream)", first + i as u64),
                ));
            }
        }
        for (name, v) in [("lifted", c.lifted), ("green", c.green)] {
            if let Some(i) = v.iter().position(|x| *x != 0.0 && *x != 1.0) {
                return Err(Error::invalid(
                    &format!("samples.{name}[{i}]"),
                    v[i],
                    &format!(
                        "masks must be 0 or 1 (sample {} of the stream)",
                        first + i as u64
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Checks a chunk, then feeds it, appending each completed window's metrics to `out`.
    pub fn feed(&mut self, c: &Chunk<'_>, out: &mut Vec<Update>) -> Result<(), Error> {
        self.check(c)?;
        for i in 0..c.fx.len() {
            let lifted = c.lifted.get(i).is_none_or(|v| *v == 1.0);
            let green = c.green.get(i).is_some_and(|v| *v == 1.0);
            if let Some(u) = self.estimator.push(c.fx[i], c.fy[i], lifted && !green) {
                out.push(u);
            }
        }
        Ok(())
    }
}
