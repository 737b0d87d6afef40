//! The task engine of a trial: one of the four tasks behind one interface, what the
//! participant observes of it and the recording row it gives.

use dyad_kit::Error;

use crate::ball_in_bowl::{BallInBowl, BallInBowlConfig, BallParams};
use crate::domain::{BallMotion, Side, TaskKind};
use crate::nail_and_hammer::{NailAndHammer, NailConfig, NailParams};
use crate::object_hit::{ObjectHit, ObjectHitConfig, ObjectHitParams};
use crate::open_loop::{OpenLoop, OpenLoopConfig, OpenLoopParams};
use crate::participant::{HandForces, Observation, Scene};
use crate::robot::{Robot, RobotParams, X, Y, Z};
use crate::trial::spec::{Setup, TrialSpec};

/// The task engine of a trial.
#[derive(Debug, Clone)]
pub(crate) enum Engine {
    Ball(Box<BallInBowl>),
    Nail(NailAndHammer),
    Open(OpenLoop),
    Hit(Box<ObjectHit>),
}

impl Engine {
    /// The engine of `spec` (validated) with `setup`, and its configuration as JSON for the
    /// recording's `config_json`.
    pub(crate) fn new(
        spec: &TrialSpec,
        setup: &Setup,
    ) -> Result<(Engine, serde_json::Value), Error> {
        let c = &spec.conditions;
        let seed = spec.participant.seed;
        let robot = RobotParams::default();
        let load = setup.loading_force_n;
        let rate = spec.physics_rate_hz;
        Ok(match c.task {
            TaskKind::BallInBowl => {
                let cfg = BallInBowlConfig {
                    ball: BallParams::for_resonance(c.resonance_hz),
                    robot,
                    haptics: c.haptics,
                    ball_moving: c.ball == BallMotion::Moving,
                    workspace: setup.workspace.clone(),
                    loading_force_n: load,
                    physics_rate_hz: rate,
                };
                let json = serde_json::to_value(&cfg).map_err(Error::internal)?;
                (Engine::Ball(Box::new(BallInBowl::new(cfg, seed))), json)
            }
            TaskKind::NailAndHammer => {
                let cfg = NailConfig {
                    nail: NailParams::default(),
                    robot,
                    loading_force_n: load,
                    physics_rate_hz: rate,
                };
                let json = serde_json::to_value(&cfg).map_err(Error::internal)?;
                (Engine::Nail(NailAndHammer::new(cfg, seed)), json)
            }
            TaskKind::OpenLoop => {
                let mut test = OpenLoopParams::default();
                // A shorter or longer trial keeps three equal efforts.
                test.effort_s = c.duration_s / f64::from(test.efforts);
                let cfg = OpenLoopConfig {
                    test,
                    robot,
                    loading_force_n: load,
                    physics_rate_hz: rate,
                };
                let json = serde_json::to_value(&cfg).map_err(Error::internal)?;
                (Engine::Open(OpenLoop::new(cfg)), json)
            }
            TaskKind::ObjectHit => {
                let cfg = ObjectHitConfig {
                    task: ObjectHitParams::default(),
                    robot,
                    primary_is_right: c.side == Side::Right,
                    haptics: c.haptics,
                    loading_force_n: load,
                    physics_rate_hz: rate,
                };
                let json = serde_json::to_value(&cfg).map_err(Error::internal)?;
                (Engine::Hit(Box::new(ObjectHit::new(cfg, seed))), json)
            }
        })
    }

    pub(crate) fn robot(&self) -> &Robot {
        match self {
            Engine::Ball(e) => e.robot(),
            Engine::Nail(e) => e.robot(),
            Engine::Open(e) => e.robot(),
            Engine::Hit(e) => e.robot(),
        }
    }

    pub(crate) fn robot_mut(&mut self) -> &mut Robot {
        match self {
            Engine::Ball(e) => e.robot_mut(),
            Engine::Nail(e) => e.robot_mut(),
            Engine::Open(e) => e.robot_mut(),
            Engine::Hit(e) => e.robot_mut(),
        }
    }

    pub(crate) fn haptic_force(&self) -> [f64; 2] {
        match self {
            Engine::Ball(e) => e.haptic_force(),
            Engine::Nail(e) => e.haptic_force(),
            Engine::Open(_) => [0.0; 2],
            Engine::Hit(e) => e.haptic_forces().0,
        }
    }

    /// The haptic assistance level (ball-in-bowl; 1 for the other tasks, whose haptics are
    /// not scaled).
    pub(crate) fn assistance(&self) -> f64 {
        match self {
            Engine::Ball(e) => e.assistance(),
            _ => 1.0,
        }
    }

    /// Sets the ball-in-bowl assistance level; false for the other tasks.
    pub(crate) fn set_assistance(&mut self, level: f64) -> bool {
        match self {
            Engine::Ball(e) => {
                e.set_assistance(level);
                true
            }
            _ => false,
        }
    }

    pub(crate) fn score(&self) -> u32 {
        match self {
            Engine::Ball(e) => e.score(),
            Engine::Nail(e) => e.hits(),
            Engine::Open(_) => 0,
            Engine::Hit(e) => {
                let (a, b) = e.hits();
                a + b
            }
        }
    }

    pub(crate) fn green(&self) -> bool {
        match self {
            Engine::Ball(e) => e.config().ball_moving && e.green(),
            _ => false,
        }
    }

    pub(crate) fn step(&mut self, f: &HandForces) {
        match self {
            Engine::Ball(e) => {
                e.step(f.primary);
            }
            Engine::Nail(e) => e.step(f.primary),
            Engine::Open(e) => e.step(f.primary),
            Engine::Hit(e) => e.step(f.primary, f.other),
        }
    }

    pub(crate) fn observation(
        &self,
        sample_index: usize,
        dt: f64,
        t: f64,
        haptics_on: bool,
        haptic_level: f64,
        load: f64,
    ) -> Observation<'_> {
        let s = self.robot().state();
        let (other_position, other_velocity, other_haptic_force) = match self {
            Engine::Hit(e) => {
                let (p, v) = e.other_state();
                (p, v, e.haptic_forces().1)
            }
            _ => ([0.0; 2], [0.0; 2], [0.0; 2]),
        };
        let scene = match self {
            Engine::Ball(e) => Scene::BallInBowl(e.view()),
            Engine::Nail(e) => Scene::NailAndHammer(e.view()),
            Engine::Open(e) => Scene::OpenLoop(e.view()),
            Engine::Hit(e) => Scene::ObjectHit(e.view()),
        };
        Observation {
            t,
            dt,
            sample_index,
            position: s.position,
            velocity: s.velocity,
            lifted: self.robot().lifted(),
            haptic_force: self.haptic_force(),
            haptics_on,
            haptic_level: if haptics_on { haptic_level } else { 0.0 },
            loading_force_n: load,
            other_position,
            other_velocity,
            other_haptic_force,
            scene,
        }
    }

    /// One row in the order of the task's channels: the state at time `t` and the forces
    /// applied from then on.
    pub(crate) fn row(&self, t: f64, f: &HandForces, out: &mut Vec<f64>) {
        out.clear();
        let s = self.robot().state();
        let haptic = self.haptic_force();
        let mask = |b: bool| if b { 1.0 } else { 0.0 };
        out.extend_from_slice(&[
            t,
            s.position[X],
            s.position[Y],
            s.position[Z],
            f.primary[X],
            f.primary[Y],
            f.primary[Z],
            haptic[0],
            haptic[1],
        ]);
        match self {
            Engine::Ball(e) => {
                let ball = e.ball();
                let target = e.nearest_target();
                out.extend_from_slice(&[
                    ball.theta[0],
                    ball.theta[1],
                    ball.omega[0],
                    ball.omega[1],
                    e.energy(),
                    target[0],
                    target[1],
                ]);
            }
            Engine::Nail(e) => {
                let v = e.view();
                out.extend_from_slice(&[
                    v.angle_rad.to_degrees(),
                    v.head[0],
                    v.head[1],
                    f64::from(v.hits_on_nail),
                    f64::from(e.nails_done()),
                ]);
            }
            Engine::Open(e) => out.push(f64::from(e.view().effort)),
            Engine::Hit(e) => {
                let (p, _) = e.other_state();
                let (_, ho) = e.haptic_forces();
                let (hp, hother) = e.hits();
                out.extend_from_slice(&[
                    p[0],
                    p[1],
                    f.other[0],
                    f.other[1],
                    ho[0],
                    ho[1],
                    e.on_screen() as f64,
                    e.released() as f64,
                    f64::from(hp),
                    f64::from(hother),
                    f64::from(e.misses()),
                ]);
            }
        }
        out.extend_from_slice(&[
            f64::from(self.score()),
            mask(self.robot().lifted()),
            mask(self.green()),
        ]);
    }
}
