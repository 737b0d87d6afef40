//! The navigation gridworlds of thesis section 4.3: a 9x9 board of binary RGB pixels
//! (walls [1,1,1], maze [0,0,0], listener [0,1,0], target [0,0,1]), a listener that moves
//! through it and a speaker that sees the whole board turned to the listener's heading.
//!
//! Figure 4.1 (the maze drawings) is not in the text of the thesis, so the three layouts
//! below are reconstructions that keep every fact the text states: the T-maze's start is
//! the bottom middle cell, its 4 goals are the corners and every goal is 9 moves away with
//! two junctions on the way; dead ends has 5 goals and, at its first junction, the listener
//! sees a corridor ahead yet must turn for 4 of the 5 goals; four rooms has 32 goals.
//!
//! Actions are relative to the listener's heading (the speaker's view is turned to that
//! heading, and the thesis reads a message as "move up" in a corridor but "move right" at a
//! junction): 0 = up (ahead), 1 = down (turn back), 2 = right, 3 = left, 4 = stay. A move
//! into a wall leaves position and heading unchanged; a move turns the heading to the
//! direction moved.

use crate::rng::Rng;

pub const SIZE: usize = 9;
/// Pixels of the speaker's view: 9 x 9 x 3 (height by width by RGB).
pub const SPEAKER_VIEW: usize = SIZE * SIZE * 3;
/// Pixels of the listener's partial view: the 3 cells ahead (front-left, front, front-right).
pub const LISTENER_VIEW: usize = 9;
pub const N_ACTIONS: usize = 5;
pub const STAY: usize = 4;
pub const ACTION_NAMES: [&str; N_ACTIONS] = ["up", "down", "right", "left", "stay"];
/// Episode timeout in steps (section 4.3).
pub const TIMEOUT: u32 = 100;

const WALL: [f32; 3] = [1.0, 1.0, 1.0];
const AGENT: [f32; 3] = [0.0, 1.0, 0.0];
const TARGET: [f32; 3] = [0.0, 0.0, 1.0];

/// Which maze.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
pub enum EnvKind {
    #[serde(rename = "tmaze")]
    #[value(name = "tmaze")]
    TMaze,
    #[serde(rename = "dead-ends")]
    DeadEnds,
    #[serde(rename = "four-rooms")]
    FourRooms,
}

impl EnvKind {
    pub const ALL: [EnvKind; 3] = [EnvKind::TMaze, EnvKind::DeadEnds, EnvKind::FourRooms];
    pub fn name(self) -> &'static str {
        match self {
            EnvKind::TMaze => "tmaze",
            EnvKind::DeadEnds => "dead-ends",
            EnvKind::FourRooms => "four-rooms",
        }
    }
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == s)
    }
    /// The board: '#' wall, '.' maze, 'S' start (maze), 'G' a possible goal (maze).
    fn rows(self) -> [&'static str; SIZE] {
        match self {
            EnvKind::TMaze => [
                "#########",
                "#G#####G#",
                "#.#####.#",
                "#.#####.#",
                "#.......#",
                "#.##.##.#",
                "#.##.##.#",
                "#G##S##G#",
                "#########",
            ],
            EnvKind::DeadEnds => [
                "#########",
                "#G.#G#.G#",
                "#.##.##.#",
                "#.......#",
                "#.##.##.#",
                "#G##.##G#",
                "####.####",
                "####S####",
                "#########",
            ],
            // Four 3x3 rooms joined by four doors; the listener starts in the centre of the
            // bottom-left room and the goal is any room cell but the four room centres
            // (36 - 4 = 32 goals).
            EnvKind::FourRooms => [
                "#########",
                "#GGG#GGG#",
                "#G.G.G.G#",
                "#GGG#GGG#",
                "##.###.##",
                "#GGG#GGG#",
                "#GSG.G.G#",
                "#GGG#GGG#",
                "#########",
            ],
        }
    }
}

/// The listener's heading on the board; rows grow downwards.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heading {
    North,
    East,
    South,
    West,
}

impl Heading {
    fn delta(self) -> (i32, i32) {
        match self {
            Heading::North => (-1, 0),
            Heading::East => (0, 1),
            Heading::South => (1, 0),
            Heading::West => (0, -1),
        }
    }
    pub fn from_index(i: usize) -> Self {
        [Heading::North, Heading::East, Heading::South, Heading::West][i % 4]
    }
    pub fn index(self) -> usize {
        self as usize
    }
    /// The heading after a relative action (0 up, 1 down, 2 right, 3 left).
    pub fn turned(self, action: usize) -> Self {
        let k = match action {
            0 => 0,
            1 => 2,
            2 => 1,
            _ => 3,
        };
        Self::from_index(self.index() + k)
    }
}

/// A maze's fixed layout.
#[derive(Debug, Clone)]
pub struct Layout {
    pub kind: EnvKind,
    pub wall: [[bool; SIZE]; SIZE],
    pub start: (usize, usize),
    pub goals: Vec<(usize, usize)>,
    /// Fewest moves from the start to each goal (breadth-first search), s_opt of eq. 4.2.
    pub optimal_steps: Vec<u32>,
}

impl Layout {
    pub fn new(kind: EnvKind) -> Self {
        let mut wall = [[false; SIZE]; SIZE];
        let mut start = (0, 0);
        let mut goals = Vec::new();
        for (r, row) in kind.rows().iter().enumerate() {
            for (c, ch) in row.bytes().enumerate() {
                match ch {
                    b'#' => wall[r][c] = true,
                    b'S' => start = (r, c),
                    b'G' => goals.push((r, c)),
                    _ => {}
                }
            }
        }
        let dist = bfs(&wall, start);
        let optimal_steps = goals.iter().map(|&(r, c)| dist[r][c]).collect();
        Layout {
            kind,
            wall,
            start,
            goals,
            optimal_steps,
        }
    }
}

fn bfs(wall: &[[bool; SIZE]; SIZE], from: (usize, usize)) -> [[u32; SIZE]; SIZE] {
    let mut dist = [[u32::MAX; SIZE]; SIZE];
    let mut queue = std::collections::VecDeque::new();
    dist[from.0][from.1] = 0;
    queue.push_back(from);
    while let Some((r, c)) = queue.pop_front() {
        for (dr, dc) in [(-1i32, 0i32), (1, 0), (0, 1), (0, -1)] {
            let (nr, nc) = ((r as i32 + dr) as usize, (c as i32 + dc) as usize);
            if nr < SIZE && nc < SIZE && !wall[nr][nc] && dist[nr][nc] == u32::MAX {
                dist[nr][nc] = dist[r][c] + 1;
                queue.push_back((nr, nc));
            }
        }
    }
    dist
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outcome {
    /// The listener reached the target (reward 1).
    pub reached: bool,
    /// The episode is over (target reached or timeout).
    pub done: bool,
}

/// One episode's world: the listener's cell and heading, the target, the step count.
#[derive(Debug, Clone)]
pub struct Env {
    pub layout: std::sync::Arc<Layout>,
    pub pos: (usize, usize),
    pub heading: Heading,
    pub goal_index: usize,
    pub steps: u32,
    pub rng: Rng,
}

impl Env {
    pub fn new(layout: std::sync::Arc<Layout>, seed: u64) -> Self {
        let mut e = Env {
            pos: layout.start,
            layout,
            heading: Heading::North,
            goal_index: 0,
            steps: 0,
            rng: Rng::new(seed),
        };
        e.reset();
        e
    }

    /// A new episode: the listener at the start facing up, a goal drawn uniformly.
    pub fn reset(&mut self) {
        self.pos = self.layout.start;
        self.heading = Heading::North;
        self.goal_index = self.rng.below(self.layout.goals.len());
        self.steps = 0;
    }

    pub fn goal(&self) -> (usize, usize) {
        self.layout.goals[self.goal_index]
    }

    pub fn optimal_steps(&self) -> u32 {
        self.layout.optimal_steps[self.goal_index]
    }

    /// The cell one move away in `heading`, if it is not a wall.
    fn ahead(&self, heading: Heading) -> Option<(usize, usize)> {
        let (dr, dc) = heading.delta();
        let (r, c) = (
            (self.pos.0 as i32 + dr) as usize,
            (self.pos.1 as i32 + dc) as usize,
        );
        (r < SIZE && c < SIZE && !self.layout.wall[r][c]).then_some((r, c))
    }

    /// Takes a listener action (0..5); the caller resets after `done`.
    pub fn step(&mut self, action: usize) -> Outcome {
        self.steps += 1;
        if action < STAY {
            let h = self.heading.turned(action);
            if let Some(cell) = self.ahead(h) {
                self.pos = cell;
                self.heading = h;
            }
        }
        let reached = self.pos == self.goal();
        Outcome {
            reached,
            done: reached || self.steps >= TIMEOUT,
        }
    }

    /// A shortest-path action toward the goal, relative to the heading (0-3), for the
    /// oracle speaker of the listener-only sanity check.
    pub fn optimal_action(&self) -> usize {
        let dist = bfs(&self.layout.wall, self.goal());
        let here = dist[self.pos.0][self.pos.1];
        for a in 0..STAY {
            let h = self.heading.turned(a);
            if let Some((r, c)) = self.ahead(h)
                && dist[r][c] < here
            {
                return a;
            }
        }
        STAY
    }

    fn pixel(&self, r: usize, c: usize) -> [f32; 3] {
        if (r, c) == self.pos {
            AGENT
        } else if (r, c) == self.goal() {
            TARGET
        } else if self.layout.wall[r][c] {
            WALL
        } else {
            [0.0; 3]
        }
    }

    /// The speaker's view (9 x 9 x 3, row-major, RGB last), turned so that the listener's
    /// heading points up: view pixel (i, j) shows board cell centre + (i - 4)(-h) + (j - 4)r,
    /// with h the heading and r the direction to its right.
    pub fn speaker_view(&self, out: &mut [f32]) {
        let (hr, hc) = self.heading.delta();
        let (rr, rc) = self.heading.turned(2).delta();
        let centre = (SIZE / 2) as i32;
        for i in 0..SIZE {
            for j in 0..SIZE {
                let (u, v) = (i as i32 - centre, j as i32 - centre);
                let r = (centre - u * hr + v * rr) as usize;
                let c = (centre - u * hc + v * rc) as usize;
                let o = (i * SIZE + j) * 3;
                out[o..o + 3].copy_from_slice(&self.pixel(r, c));
            }
        }
    }

    /// The listener's partial view: front-left, front, front-right cells (RGB each).
    pub fn listener_view(&self, out: &mut [f32]) {
        let (hr, hc) = self.heading.delta();
        let (rr, rc) = self.heading.turned(2).delta();
        for (k, side) in [-1i32, 0, 1].into_iter().enumerate() {
            let r = (self.pos.0 as i32 + hr + side * rr) as usize;
            let c = (self.pos.1 as i32 + hc + side * rc) as usize;
            let px = if r < SIZE && c < SIZE {
                self.pixel(r, c)
            } else {
                WALL
            };
            out[k * 3..k * 3 + 3].copy_from_slice(&px);
        }
    }
}

/// Many environments stepped together, each with its own seed.
#[derive(Debug, Clone)]
pub struct VecEnv {
    pub envs: Vec<Env>,
}

impl VecEnv {
    pub fn new(kind: EnvKind, n: usize, seed: u64) -> Self {
        let layout = std::sync::Arc::new(Layout::new(kind));
        let envs = (0..n)
            .map(|i| Env::new(layout.clone(), dyad_kit::rng::derive_seed(seed, i as u64)))
            .collect();
        VecEnv { envs }
    }
    pub fn len(&self) -> usize {
        self.envs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn env_with_goal(kind: EnvKind, goal: (usize, usize)) -> Env {
        let layout = Arc::new(Layout::new(kind));
        let mut e = Env::new(layout, 0);
        e.goal_index = e.layout.goals.iter().position(|&g| g == goal).unwrap();
        e
    }

    #[test]
    fn goal_counts_and_optima() {
        let t = Layout::new(EnvKind::TMaze);
        assert_eq!(t.goals.len(), 4);
        assert_eq!(t.start, (7, 4));
        // Every T-maze goal is 9 moves from the start (section 4.5, s_opt = 9).
        assert_eq!(t.optimal_steps, vec![9, 9, 9, 9]);
        assert_eq!(Layout::new(EnvKind::DeadEnds).goals.len(), 5);
        let f = Layout::new(EnvKind::FourRooms);
        assert_eq!(f.goals.len(), 32);
        assert!(f.optimal_steps.iter().all(|&s| s > 0 && s < 20));
    }

    #[test]
    fn tmaze_optimum_is_nine_steps_by_actions() {
        // up x3 to the junction, left, up x2 to the second junction, right, up x2: top-left.
        let mut e = env_with_goal(EnvKind::TMaze, (1, 1));
        let plan = [0, 0, 0, 3, 0, 0, 2, 0, 0];
        for (k, &a) in plan.iter().enumerate() {
            let o = e.step(a);
            assert_eq!(o.reached, k == plan.len() - 1, "step {k}");
        }
        assert_eq!(e.steps, 9);
        // No shorter plan exists: exhaustive search over all 5^8 plans of 8 steps.
        let base = env_with_goal(EnvKind::TMaze, (1, 1));
        for code in 0..5usize.pow(8) {
            let mut e = base.clone();
            let mut c = code;
            for _ in 0..8 {
                assert!(!e.step(c % 5).reached);
                c /= 5;
            }
        }
    }

    #[test]
    fn walls_block_and_keep_heading() {
        let mut e = env_with_goal(EnvKind::TMaze, (1, 7));
        e.step(2); // right from the start corridor is a wall
        assert_eq!((e.pos, e.heading), ((7, 4), Heading::North));
        e.step(1); // back is the border wall
        assert_eq!((e.pos, e.heading), ((7, 4), Heading::North));
        e.step(4); // stay
        assert_eq!((e.pos, e.heading, e.steps), ((7, 4), Heading::North, 3));
    }

    #[test]
    fn timeout_ends_the_episode() {
        let mut e = env_with_goal(EnvKind::TMaze, (1, 1));
        for k in 1..=TIMEOUT {
            let o = e.step(STAY);
            assert_eq!(o.done, k == TIMEOUT);
            assert!(!o.reached);
        }
    }

    fn px(view: &[f32], i: usize, j: usize) -> [f32; 3] {
        let o = (i * SIZE + j) * 3;
        [view[o], view[o + 1], view[o + 2]]
    }

    #[test]
    fn speaker_view_turns_with_the_heading() {
        let mut e = env_with_goal(EnvKind::TMaze, (1, 1));
        let mut v = vec![0.0; SPEAKER_VIEW];
        e.speaker_view(&mut v);
        // Heading north: the board as it is.
        assert_eq!(px(&v, 7, 4), AGENT);
        assert_eq!(px(&v, 1, 1), TARGET);
        assert_eq!(px(&v, 0, 0), WALL);
        assert_eq!(px(&v, 4, 2), [0.0; 3]);
        // At the junction (4,4) turn left: heading west. The west of the board is now up,
        // so the target (top-left of the board) shows at the top-right of the view and the
        // agent at the centre.
        for a in [0, 0, 0, 3] {
            e.step(a);
        }
        assert_eq!((e.pos, e.heading), ((4, 3), Heading::West));
        e.speaker_view(&mut v);
        // Heading west, h = (0,-1), r = (-1,0): view (i, j) shows board (4 - (j-4), 4 + (i-4)).
        assert_eq!(px(&v, 3, 4), AGENT); // board (4,3)
        assert_eq!(px(&v, 2, 4), [0.0; 3]); // board (4,2), the cell ahead, is maze
        assert_eq!(px(&v, 3, 5), WALL); // board (3,3)
        assert_eq!(px(&v, 1, 7), TARGET); // board (1,1)
        // Every pixel is a board pixel moved by the same quarter turn: compare all 81.
        for i in 0..SIZE {
            for j in 0..SIZE {
                assert_eq!(px(&v, i, j), e.pixel(8 - j, i), "{i},{j}");
            }
        }
    }

    #[test]
    fn listener_sees_three_pixels_ahead() {
        let mut e = env_with_goal(EnvKind::TMaze, (1, 1));
        let mut v = [0.0; LISTENER_VIEW];
        e.listener_view(&mut v);
        // Start corridor: wall, maze, wall.
        assert_eq!(v, [1., 1., 1., 0., 0., 0., 1., 1., 1.]);
        for a in [0, 0, 0] {
            e.step(a);
        }
        // At the first junction: three walls ahead.
        e.listener_view(&mut v);
        assert_eq!(v, [1.0; 9]);
        e.step(3);
        e.step(0);
        e.step(0);
        assert_eq!((e.pos, e.heading), ((4, 1), Heading::West));
        e.listener_view(&mut v);
        assert_eq!(v, [1.0; 9]); // the second junction looks like the first
        e.step(2);
        e.step(0);
        // One below the target, facing it: wall, target, wall.
        e.listener_view(&mut v);
        assert_eq!(v, [1., 1., 1., 0., 0., 1., 1., 1., 1.]);
    }

    #[test]
    fn each_env_has_its_own_seed() {
        let mut a = VecEnv::new(EnvKind::FourRooms, 8, 5);
        let b = VecEnv::new(EnvKind::FourRooms, 8, 5);
        let goals: Vec<usize> = a.envs.iter().map(|e| e.goal_index).collect();
        assert_eq!(
            goals,
            b.envs.iter().map(|e| e.goal_index).collect::<Vec<_>>()
        );
        assert!(goals.iter().any(|&g| g != goals[0]));
        // Goals over many resets cover every goal about uniformly.
        let mut counts = [0usize; 4];
        let mut t = VecEnv::new(EnvKind::TMaze, 1, 9);
        for _ in 0..4000 {
            t.envs[0].reset();
            counts[t.envs[0].goal_index] += 1;
        }
        assert!(
            counts.iter().all(|&c| (800..1200).contains(&c)),
            "{counts:?}"
        );
        a.envs[0].reset();
    }
}
