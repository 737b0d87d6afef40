//! The gRPC face of the task library: protobuf <-> domain, nothing else.

use std::pin::Pin;

use dyad_kit::{Error, Result};
use dyad_proto::tasks::v1 as pb;
use futures_util::Stream;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status};
use tracing::warn;

use crate::coefficients::{Trajectory, trajectory_coefficients};
use crate::definition::{DEFAULT_BETA, Label};
use crate::density::marginal_image;
use crate::formats;
use crate::metric::ergodic_metric;
use crate::models::Model;
use crate::planner::{
    MAX_HORIZON, NegativeDensityWeight, Obstacle, Planner, PlannerConfig, run_closed_loop,
};
use crate::store::{self, Store};

/// Most control steps one Plan call runs.
pub const MAX_PLAN_STEPS: u32 = 100_000;
/// Plan steps buffered toward a slow client before the planner waits.
const PLAN_BUFFER: usize = 64;

#[derive(Debug, Clone)]
pub struct Service {
    store: Store,
}

impl Service {
    pub fn new(store: Store) -> Service {
        Service { store }
    }
}

fn label_from(v: i32) -> Result<Label> {
    match pb::Label::try_from(v) {
        Ok(pb::Label::Positive) => Ok(Label::Positive),
        Ok(pb::Label::Negative) => Ok(Label::Negative),
        _ => Err(Error::invalid(
            "label",
            v,
            "must be LABEL_POSITIVE or LABEL_NEGATIVE",
        )),
    }
}

fn label_to(l: Label) -> i32 {
    match l {
        Label::Positive => pb::Label::Positive as i32,
        Label::Negative => pb::Label::Negative as i32,
    }
}

fn task_from(t: &pb::Task) -> store::Task {
    store::Task {
        task_id: t.task_id.clone(),
        name: t.name.clone(),
        dimensions: t
            .dimensions
            .iter()
            .map(|d| store::Dimension {
                name: d.name.clone(),
                unit: d.unit.clone(),
                lo: d.lo,
                hi: d.hi,
                wraps: d.wraps,
            })
            .collect(),
        order: t.order as usize,
        created_at: String::new(),
    }
}

fn task_to(t: store::Task) -> pb::Task {
    pb::Task {
        task_id: t.task_id,
        name: t.name,
        dimensions: t
            .dimensions
            .into_iter()
            .map(|d| pb::Dimension {
                name: d.name,
                unit: d.unit,
                lo: d.lo,
                hi: d.hi,
                wraps: d.wraps,
            })
            .collect(),
        order: t.order as u32,
        created_at: t.created_at,
    }
}

fn traj_from(t: &pb::Trajectory, dims: usize) -> Result<Trajectory> {
    if dims == 0 || t.values.len() != t.t.len() * dims {
        return Err(Error::invalid(
            "trajectory.values",
            t.values.len(),
            &format!("need {dims} values per sample for {} samples", t.t.len()),
        ));
    }
    Trajectory::new(dims, t.t.clone(), t.values.clone())
}

fn traj_to(t: &Trajectory) -> pb::Trajectory {
    pb::Trajectory {
        t: t.times.clone(),
        values: t.states.clone(),
    }
}

fn demo_to(d: store::Demonstration) -> pb::Demonstration {
    pb::Demonstration {
        demonstration_id: d.demonstration_id,
        task_id: d.task_id,
        label: label_to(d.label),
        weight: d.weight,
        demonstrator: d.demonstrator,
        device: d.device,
        recorded_at: d.recorded_at,
        duration_s: d.duration_s,
        samples: d.samples as u32,
        trajectory: d.trajectory.as_ref().map(traj_to),
        created_at: d.created_at,
    }
}

type PlanStream = Pin<Box<dyn Stream<Item = Result<pb::PlanStep, Status>> + Send>>;

#[tonic::async_trait]
impl pb::task_library_server::TaskLibrary for Service {
    async fn create_task(
        &self,
        req: Request<pb::CreateTaskRequest>,
    ) -> Result<Response<pb::Task>, Status> {
        let t = req
            .into_inner()
            .task
            .ok_or_else(|| Error::invalid("task", "absent", "is required"))?;
        let stored = self.store.create_task(&task_from(&t)).await?;
        Ok(Response::new(task_to(stored.record)))
    }

    async fn get_task(
        &self,
        req: Request<pb::GetTaskRequest>,
    ) -> Result<Response<pb::Task>, Status> {
        Ok(Response::new(task_to(
            self.store.get_task(&req.into_inner().task_id).await?,
        )))
    }

    async fn list_tasks(
        &self,
        _req: Request<pb::ListTasksRequest>,
    ) -> Result<Response<pb::ListTasksResponse>, Status> {
        let tasks = self
            .store
            .list_tasks()
            .await?
            .into_iter()
            .map(task_to)
            .collect();
        Ok(Response::new(pb::ListTasksResponse { tasks }))
    }

    async fn add_demonstration(
        &self,
        req: Request<pb::AddDemonstrationRequest>,
    ) -> Result<Response<pb::Demonstration>, Status> {
        let r = req.into_inner();
        let label = label_from(r.label)?;
        let task = self.store.get_task(&r.task_id).await?;
        let dims = task.dimensions.len();
        let trajectory = match &r.samples {
            Some(pb::add_demonstration_request::Samples::Trajectory(t)) => traj_from(t, dims)?,
            Some(pb::add_demonstration_request::Samples::Text(text)) => {
                match pb::Format::try_from(r.format) {
                    Ok(pb::Format::Csv) => formats::from_csv(text, Some(&task.names()))?.0,
                    Ok(pb::Format::Json) => formats::from_json(text, dims)?,
                    _ => {
                        return Err(Error::invalid(
                            "format",
                            r.format,
                            "text needs FORMAT_CSV or FORMAT_JSON",
                        )
                        .into());
                    }
                }
            }
            None => {
                return Err(
                    Error::invalid("samples", "absent", "need a trajectory or text").into(),
                );
            }
        };
        let stored = self
            .store
            .add_demonstration(&store::NewDemonstration {
                task_id: r.task_id,
                label,
                weight: r.weight,
                demonstrator: r.demonstrator,
                device: r.device,
                recorded_at: r.recorded_at,
                trajectory,
            })
            .await?;
        Ok(Response::new(demo_to(stored.record)))
    }

    async fn get_demonstration(
        &self,
        req: Request<pb::GetDemonstrationRequest>,
    ) -> Result<Response<pb::Demonstration>, Status> {
        let d = self
            .store
            .get_demonstration(&req.into_inner().demonstration_id, true)
            .await?;
        Ok(Response::new(demo_to(d)))
    }

    async fn list_demonstrations(
        &self,
        req: Request<pb::ListDemonstrationsRequest>,
    ) -> Result<Response<pb::ListDemonstrationsResponse>, Status> {
        let demonstrations = self
            .store
            .list_demonstrations(&req.into_inner().task_id)
            .await?
            .into_iter()
            .map(demo_to)
            .collect();
        Ok(Response::new(pb::ListDemonstrationsResponse {
            demonstrations,
        }))
    }

    async fn export_demonstration(
        &self,
        req: Request<pb::ExportDemonstrationRequest>,
    ) -> Result<Response<pb::ExportDemonstrationResponse>, Status> {
        let r = req.into_inner();
        let d = self
            .store
            .get_demonstration(&r.demonstration_id, true)
            .await?;
        let task = self.store.get_task(&d.task_id).await?;
        let traj = d
            .trajectory
            .ok_or_else(|| Error::internal("demonstration read without samples"))?;
        let text = match pb::Format::try_from(r.format) {
            Ok(pb::Format::Csv) => formats::to_csv(&traj, &task.names()),
            Ok(pb::Format::Json) => formats::to_json(&traj),
            _ => {
                return Err(Error::invalid(
                    "format",
                    r.format,
                    "must be FORMAT_CSV or FORMAT_JSON",
                )
                .into());
            }
        };
        Ok(Response::new(pb::ExportDemonstrationResponse { text }))
    }

    async fn get_definition(
        &self,
        req: Request<pb::GetDefinitionRequest>,
    ) -> Result<Response<pb::TaskDefinition>, Status> {
        let r = req.into_inner();
        let task = self.store.get_task(&r.task_id).await?;
        let basis = task.basis()?;
        let beta = r.beta.unwrap_or(DEFAULT_BETA);
        let side = |v: u32| if v == 0 { 64 } else { v as usize };
        let dims = if r.image_dim_x == 0 && r.image_dim_y == 0 {
            (0, if basis.dims() > 1 { 1 } else { 0 })
        } else {
            (r.image_dim_x as usize, r.image_dim_y as usize)
        };
        // Check the image request before a version is stored for it.
        marginal_image(
            &basis,
            &basis.uniform(),
            dims,
            side(r.image_width),
            side(r.image_height),
        )?;
        let def = self
            .store
            .definition(&r.task_id, &r.demonstration_ids, beta)
            .await?;
        let img = marginal_image(
            &basis,
            &def.coefficients,
            dims,
            side(r.image_width),
            side(r.image_height),
        )?;
        Ok(Response::new(pb::TaskDefinition {
            task_id: def.task_id,
            version: def.version,
            kind: def.kind,
            beta: def.beta,
            demonstration_ids: def.demonstration_ids,
            weights: def.weights,
            coefficients: def.coefficients,
            image: Some(pb::DensityImage {
                width: img.width as u32,
                height: img.height as u32,
                dim_x: img.dims.0 as u32,
                dim_y: img.dims.1 as u32,
                values: img.values,
            }),
            created_at: def.created_at,
        }))
    }

    type PlanStream = PlanStream;

    async fn plan(
        &self,
        req: Request<pb::PlanRequest>,
    ) -> Result<Response<Self::PlanStream>, Status> {
        let r = req.into_inner();
        let model = Model::from_name(&r.model)?;
        if r.steps == 0 || r.steps > MAX_PLAN_STEPS {
            return Err(Error::invalid(
                "steps",
                r.steps,
                &format!("must be 1 to {MAX_PLAN_STEPS}"),
            )
            .into());
        }
        let mut config = PlannerConfig::for_model(&model);
        if let Some(h) = r.horizon {
            if h == 0 || h as usize > MAX_HORIZON {
                return Err(Error::invalid(
                    "horizon",
                    h,
                    &format!("must be 1 to {MAX_HORIZON} knots"),
                )
                .into());
            }
            config.horizon = h as usize;
        }
        if let Some(w) = r.negative_density_weight {
            if !(w.is_finite() && w >= 0.0) {
                return Err(Error::invalid(
                    "negative_density_weight",
                    w,
                    "must be finite and >= 0",
                )
                .into());
            }
            config.negative_density_weight = NegativeDensityWeight::Absolute(w);
        }
        config.obstacles = r
            .obstacles
            .iter()
            .map(|o| Obstacle {
                center: [o.x, o.y],
                radius: o.radius,
            })
            .collect();
        let task = self.store.get_task(&r.task_id).await?;
        let basis = task.basis()?;
        let def = self.store.get_definition(&r.task_id, r.version).await?;
        let x0 = if r.initial_state.is_empty() {
            match model {
                Model::CartPole(_) => vec![std::f64::consts::PI, 0.0, 0.0, 0.0],
                Model::DoubleIntegrator(_) => {
                    let d = basis.domain();
                    vec![
                        (d.lo[0] + d.hi[0]) / 2.0,
                        (d.lo[d.dims() - 1] + d.hi[d.dims() - 1]) / 2.0,
                        0.0,
                        0.0,
                    ]
                }
            }
        } else {
            r.initial_state.clone()
        };
        let mut planner = Planner::new(model, basis, def.coefficients, config)?;
        // Checks the initial state before the stream opens.
        if x0.len() != 4 || x0.iter().any(|v| !v.is_finite()) {
            return Err(
                Error::invalid("initial_state", format!("{x0:?}"), "need 4 finite values").into(),
            );
        }
        let (tx, rx) = mpsc::channel(PLAN_BUFFER);
        let steps = r.steps as usize;
        let period = planner.control_period();
        tokio::task::spawn_blocking(move || {
            let result = run_closed_loop(&mut planner, &x0, steps, |i, report, x| {
                let msg = pb::PlanStep {
                    index: i as u32,
                    t: (i + 1) as f64 * period,
                    state: x.to_vec(),
                    control: report.control.clone(),
                    solve_seconds: report.solve_seconds,
                    fell_back: report.fell_back,
                };
                // A client that went away ends the run at this step.
                tx.blocking_send(Ok(msg)).is_ok()
            });
            if let Err(e) = result {
                warn!(error = %e, "plan run failed");
                let _ = tx.blocking_send(Err(e.into()));
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn evaluate(
        &self,
        req: Request<pb::EvaluateRequest>,
    ) -> Result<Response<pb::EvaluateResponse>, Status> {
        let r = req.into_inner();
        let task = self.store.get_task(&r.task_id).await?;
        let basis = task.basis()?;
        let def = self.store.get_definition(&r.task_id, r.version).await?;
        let t = r
            .trajectory
            .ok_or_else(|| Error::invalid("trajectory", "absent", "is required"))?;
        let traj = traj_from(&t, basis.dims())?;
        let c = trajectory_coefficients(&basis, &traj)?;
        let ergodic_metric = ergodic_metric(&basis, &c, &def.coefficients)?;
        Ok(Response::new(pb::EvaluateResponse {
            ergodic_metric,
            version: def.version,
        }))
    }
}
