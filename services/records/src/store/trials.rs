//! Trials with their recordings: the header and conditions in `trials`, each channel's samples
//! in `trial_channels` as one blob of little-endian f64 (exact, bit for bit).

use dyad_kit::auth::Caller;
use dyad_kit::{Error, Result};
use sqlx::AnyConnection;
use sqlx::any::AnyRow;
use tracing::info;

use super::create::{Create, Kind, Parent};
use super::rows::{SESSION, db, flag, get, get_bool, get_u32, require_exists, stored_enum};
use super::{Access, Store};
use crate::model::{
    ArmRole, BallMotion, Channel, Conditions, Series, Side, Stored, Task, Trial, TrialHeader,
    TrialRef,
};
use crate::{digest, validate};

macro_rules! trial_columns {
    () => {
        "trial_id, session_id, ordinal, task, resonance_hz, haptics, ball, side, arm_role, \
         loading_fraction, duration_s, sample_rate_hz, start_time_s, n_samples, status, \
         excluded, exclusion_reason, config_json, seed, task_score"
    };
}

/// Samples as little-endian IEEE 754 doubles: exact, bit for bit, NaN payloads and -0 included.
fn encode_values(values: &[f64]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(values.len() * 8);
    for v in values {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    bytes
}

/// The inverse of [`encode_values`]; `None` unless `data` holds exactly `n` values.
fn decode_values(data: &[u8], n: usize) -> Option<Vec<f64>> {
    if data.len() != n.checked_mul(8)? {
        return None;
    }
    data.chunks_exact(8)
        .map(|c| <[u8; 8]>::try_from(c).ok().map(f64::from_le_bytes))
        .collect()
}

/// A trial's header and conditions (the series is in other rows).
fn header_from_row(row: &AnyRow) -> Result<TrialHeader> {
    let seed: String = get(row, "seed")?;
    Ok(TrialHeader {
        trial_id: get(row, "trial_id")?,
        session_id: get(row, "session_id")?,
        ordinal: get_u32(row, "ordinal")?,
        conditions: Conditions {
            task: stored_enum(row, "task", Task::from_str_name)?,
            resonance_hz: get(row, "resonance_hz")?,
            haptics: get_bool(row, "haptics")?,
            ball: stored_enum(row, "ball", BallMotion::from_str_name)?,
            side: stored_enum(row, "side", Side::from_str_name)?,
            arm_role: stored_enum(row, "arm_role", ArmRole::from_str_name)?,
            loading_fraction: get(row, "loading_fraction")?,
            duration_s: get(row, "duration_s")?,
        },
        status: get(row, "status")?,
        excluded: get_bool(row, "excluded")?,
        exclusion_reason: get(row, "exclusion_reason")?,
        config_json: get(row, "config_json")?,
        seed: seed
            .parse()
            .map_err(|_| Error::internal(format!("stored seed {seed:?} is not a u64")))?,
        task_score: get_u32(row, "task_score")?,
        created_at: get(row, "created_at")?,
    })
}

impl Trial {
    /// Samples per channel; validation makes every channel as long as the first.
    fn samples(&self) -> usize {
        self.series.channels.first().map_or(0, |c| c.values.len())
    }
}

impl Create for Trial {
    type Record = TrialRef;
    const KIND: Kind<Self> = Kind {
        name: "trial",
        action: "store_trial",
        entity: "trial",
        digest_sql: "SELECT digest FROM trials WHERE trial_id = $1",
        validate: |t| validate::trial(t).map(|_samples| ()),
        digest: digest::trial,
    };

    fn keys(&self) -> (&str, Option<Parent<'_>>) {
        let t = &self.header;
        (&t.trial_id, Some(SESSION.of(&t.session_id)))
    }

    async fn check_unique(&self, conn: &mut AnyConnection) -> Result<()> {
        let t = &self.header;
        let holder: Option<String> = sqlx::query_scalar(
            "SELECT trial_id FROM trials WHERE session_id = $1 AND ordinal = $2",
        )
        .bind(&t.session_id)
        .bind(i64::from(t.ordinal))
        .fetch_optional(conn)
        .await
        .map_err(db)?;
        match holder {
            Some(other) => Err(Error::AlreadyExists(format!(
                "ordinal {} of session {:?} is already used by trial {other:?}",
                t.ordinal, t.session_id
            ))),
            None => Ok(()),
        }
    }

    /// Equal digests mean an identical series, hence the same sample count.
    async fn repeat(&self, _conn: &mut AnyConnection) -> Result<TrialRef> {
        self.reference()
    }

    async fn insert(&self, conn: &mut AnyConnection, digest: &str) -> Result<TrialRef> {
        let (t, c, series) = (&self.header, &self.header.conditions, &self.series);
        sqlx::query(concat!(
            "INSERT INTO trials (",
            trial_columns!(),
            ", digest) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18, $19, $20, $21)"
        ))
        .bind(&t.trial_id)
        .bind(&t.session_id)
        .bind(i64::from(t.ordinal))
        .bind(c.task.as_str_name())
        .bind(c.resonance_hz)
        .bind(flag(c.haptics))
        .bind(c.ball.as_str_name())
        .bind(c.side.as_str_name())
        .bind(c.arm_role.as_str_name())
        .bind(c.loading_fraction)
        .bind(c.duration_s)
        .bind(series.sample_rate_hz)
        .bind(series.start_time_s)
        .bind(i64::try_from(self.samples()).map_err(Error::internal)?)
        .bind(&t.status)
        .bind(flag(t.excluded))
        .bind(&t.exclusion_reason)
        .bind(&t.config_json)
        // Decimal text: a u64 seed can exceed SQLite's INTEGER.
        .bind(t.seed.to_string())
        .bind(i64::from(t.task_score))
        .bind(digest)
        .execute(&mut *conn)
        .await
        .map_err(db)?;
        for (position, ch) in series.channels.iter().enumerate() {
            sqlx::query(
                "INSERT INTO trial_channels (trial_id, position, name, unit, data)
                 VALUES ($1, $2, $3, $4, $5)",
            )
            .bind(&t.trial_id)
            .bind(i64::try_from(position).map_err(Error::internal)?)
            .bind(&ch.name)
            .bind(&ch.unit)
            .bind(encode_values(&ch.values))
            .execute(&mut *conn)
            .await
            .map_err(db)?;
        }
        self.reference()
    }

    fn log_created(&self, caller: &Caller) {
        let t = &self.header;
        info!(trial_id = %t.trial_id, session_id = %t.session_id, ordinal = t.ordinal,
            samples = self.samples(), channels = self.series.channels.len(),
            actor = %caller.actor, "trial stored");
    }
}

impl Trial {
    fn reference(&self) -> Result<TrialRef> {
        Ok(TrialRef {
            trial_id: self.header.trial_id.clone(),
            samples: u64::try_from(self.samples()).map_err(Error::internal)?,
        })
    }
}

impl Store {
    /// Stores a trial and its series in one transaction; the answer's `samples` is the number
    /// of samples per channel.
    pub async fn store_trial(&self, caller: &Caller, t: &Trial) -> Result<Stored<TrialRef>> {
        self.create(caller, t).await
    }

    /// Reads a trial with its series, channels in the order they were stored (audited).
    pub async fn get_trial(&self, caller: &Caller, id: &str) -> Result<Trial> {
        self.audit_read(caller, Access::new("read_trial", "trial", id))
            .await?;
        // One read transaction, so the header and the channels are one snapshot.
        let mut tx = self.pool.begin().await.map_err(db)?;
        let row = sqlx::query(concat!(
            "SELECT ",
            trial_columns!(),
            ", created_at FROM trials WHERE trial_id = $1"
        ))
        .bind(id)
        .fetch_optional(&mut *tx)
        .await
        .map_err(db)?
        .ok_or_else(|| Error::not_found("trial", id))?;
        let n_samples = usize::try_from(get::<i64>(&row, "n_samples")?).map_err(Error::internal)?;
        let channel_rows = sqlx::query(
            "SELECT name, unit, data FROM trial_channels WHERE trial_id = $1 ORDER BY position",
        )
        .bind(id)
        .fetch_all(&mut *tx)
        .await
        .map_err(db)?;
        tx.rollback().await.map_err(db)?;

        let channels = channel_rows
            .iter()
            .map(|ch| {
                let name: String = get(ch, "name")?;
                let data: Vec<u8> = get(ch, "data")?;
                let values = decode_values(&data, n_samples).ok_or_else(|| {
                    Error::internal(format!(
                        "trial {id:?} channel {name:?}: {} bytes stored for {n_samples} samples",
                        data.len()
                    ))
                })?;
                Ok(Channel {
                    name,
                    unit: get(ch, "unit")?,
                    values,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Trial {
            header: header_from_row(&row)?,
            series: Series {
                sample_rate_hz: get(&row, "sample_rate_hz")?,
                start_time_s: get(&row, "start_time_s")?,
                channels,
            },
        })
    }

    /// A session's trials without their series, in ordinal order (audited).
    pub async fn list_trials(&self, caller: &Caller, session_id: &str) -> Result<Vec<TrialHeader>> {
        dyad_kit::validate::client_id("session_id", session_id)?;
        self.audit_read(caller, Access::new("list_trials", "session", session_id))
            .await?;
        require_exists(&self.pool, SESSION, session_id).await?;
        let rows = sqlx::query(concat!(
            "SELECT ",
            trial_columns!(),
            ", created_at FROM trials WHERE session_id = $1 ORDER BY ordinal"
        ))
        .bind(session_id)
        .fetch_all(&self.pool)
        .await
        .map_err(db)?;
        rows.iter().map(header_from_row).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_round_trip_bit_for_bit() {
        let values = [
            0.0,
            -0.0,
            1.5,
            f64::MIN_POSITIVE,
            f64::MAX,
            -1e-300,
            123.456,
        ];
        let back = decode_values(&encode_values(&values), values.len()).expect("decodes");
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back), bits(&values));
        assert_eq!(
            decode_values(&encode_values(&values), values.len() + 1),
            None
        );
        assert_eq!(decode_values(&[0u8; 7], 1), None);
    }
}
