//! A session: its block of trials run in order, resumed from what records already holds.

use super::*;

use super::plan::Block;
use super::trial::Who;

impl Clinic {
    /// Rows of a session's stored, scored trials, keyed by ordinal.
    pub(super) async fn stored_rows(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        session_id: &str,
    ) -> Result<HashMap<u32, pb::TrialRow>, Error> {
        let stored = self
            .records
            .session_scores(caller, deadline, session_id)
            .await?;
        Ok(stored
            .iter()
            .filter_map(|(t, scores)| {
                let s = scores.iter().rev().find(|s| s.method == "standard")?;
                let c = t.conditions.unwrap_or_default();
                Some((
                    t.ordinal,
                    pb::TrialRow {
                        trial_id: t.trial_id.clone(),
                        ordinal: t.ordinal,
                        side: c.side,
                        arm_role: c.arm_role,
                        resonance_hz: c.resonance_hz,
                        energy_at_resonance: s.energy_at_resonance,
                        targets_collected: t.task_score,
                        excluded: s.excluded,
                        exclusion_reason: s.exclusion_reason.clone(),
                    },
                ))
            })
            .collect())
    }

    pub(super) async fn who(
        &self,
        caller: &Caller,
        deadline: Option<Instant>,
        participant_id: &str,
    ) -> Result<(Who, Side), Error> {
        let p = self
            .records
            .get_participant(
                caller,
                deadline,
                rpb::GetParticipantRequest {
                    participant_id: participant_id.into(),
                },
            )
            .await?;
        let assessments = self
            .records
            .list_assessments(
                caller,
                deadline,
                rpb::ListAssessmentsRequest {
                    participant_id: participant_id.into(),
                },
            )
            .await?
            .assessments;
        let group = Group::try_from(p.group).unwrap_or(Group::Unspecified);
        // The latest assessment describes the participant today; able-bodied default to the
        // maximum.
        let ue_fma = assessments.last().map_or(MAX_UE_FMA, |a| a.ue_fma_total);
        let affected = Side::try_from(p.affected_side).unwrap_or(Side::Unspecified);
        Ok((Who { group, ue_fma }, affected))
    }

    /// Runs a whole block, sending progress to `tx`. Stops early if the client goes away.
    pub(super) async fn run_block(
        &self,
        caller: Caller,
        deadline: Option<Instant>,
        block: Block,
        who: Who,
        tx: mpsc::Sender<Result<pb::SessionEvent, Status>>,
    ) -> Result<(), Error> {
        self.records
            .create_session(
                &caller,
                deadline,
                rpb::Session {
                    session_id: block.session_id.clone(),
                    participant_id: block.participant_id.clone(),
                    protocol: PROTOCOL.into(),
                    status: String::new(),
                    created_at: String::new(),
                },
            )
            .await?;
        let mut done_rows = self
            .stored_rows(&caller, deadline, &block.session_id)
            .await?;
        let planned: HashSet<u32> = block.trials.iter().map(|t| t.ordinal).collect();
        done_rows.retain(|k, _| planned.contains(k));
        let total = block.trials.len() as u32;
        let mut rows = Vec::with_capacity(block.trials.len());
        if !done_rows.is_empty() {
            tracing::info!(session_id = %block.session_id, already = done_rows.len(), "resuming session");
        }
        for t in &block.trials {
            let row = match done_rows.remove(&t.ordinal) {
                Some(row) => row,
                None => self.run_one(&caller, deadline, &block, t, who).await?,
            };
            rows.push(row.clone());
            let event = pb::SessionEvent {
                event: Some(pb::session_event::Event::TrialStored(row)),
                done: rows.len() as u32,
                total,
            };
            if tx.send(Ok(event)).await.is_err() {
                tracing::warn!(session_id = %block.session_id, "client left; session stays open to resume");
                return Ok(());
            }
        }
        let session = self
            .records
            .update_session_status(
                &caller,
                deadline,
                rpb::UpdateSessionStatusRequest {
                    session_id: block.session_id.clone(),
                    status: "completed".into(),
                },
            )
            .await?;
        let summary = pb::SessionSummary {
            session_id: block.session_id,
            participant_id: block.participant_id,
            status: session.status,
            trials: rows,
        };
        let _ = tx
            .send(Ok(pb::SessionEvent {
                event: Some(pb::session_event::Event::Summary(summary)),
                done: total,
                total,
            }))
            .await;
        Ok(())
    }
}
