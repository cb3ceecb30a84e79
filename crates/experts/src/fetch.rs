//! Scripted experts for Fetch Push and PickAndPlace.
//!
//! Both read only the observation (grip position, object position, finger state) plus the
//! world's fixed goal, so they answer "what would you do here?" for any state. Every action is
//! a proportional move of the grip towards a target point, saturated to [-1, 1].
//!
//! Push (fingers blocked): the block is pushed face-on along x or y (a corner push turns it):
//! along the axis whose contact point is nearer, go behind that face (over the block when the
//! grip starts beside or beyond it), lower to the block's height, push until that axis is
//! done, then the other; the contact point follows the block, which corrects drift.
//!
//! PickAndPlace: above the object with the fingers open, descend, close, lift and carry the
//! object to the goal, hold it there. A grasp that closed on nothing opens and starts over.

use funnel_envs::fetch::FetchWorld;
use funnel_envs::{ActError, Actor, Batch, World};
use rayon::prelude::*;

use crate::ExpertError;

/// Half the side of the block (the asset's `object0` box).
const HALF: f64 = 0.025;
/// Action per metre of grip error (an action of 1 moves the mocap by `action_scale`).
const GAIN: f64 = 10.0;
/// Action per metre of the carried block's error to the goal: the picker slows down over the
/// last ~30 cm instead of arriving at full speed, so that the demos (which end at the first
/// success) show the approach a policy must copy to stop at the goal and stay there.
const CARRY_GAIN: f64 = 3.0;
/// Height above the object at which the grip passes over it.
const CLEARANCE: f64 = 0.06;

/// Grip offset from the block's centre when touching its face (half side + finger).
const CONTACT: f64 = HALF + 0.02;
/// Push is finished when the block is this close to the goal.
const DONE: f64 = 0.01;
/// An axis needs no more pushing below this error.
const AXIS_DONE: f64 = 0.008;

fn sub2(a: [f64; 2], b: [f64; 3]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn norm2(v: [f64; 2]) -> f64 {
    (v[0] * v[0] + v[1] * v[1]).sqrt()
}

/// The grip move towards `target`, as the first three action components.
fn toward(grip: [f64; 3], target: [f64; 3]) -> [f32; 3] {
    toward_with(GAIN, grip, target)
}

/// [`toward`] with another gain.
fn toward_with(gain: f64, grip: [f64; 3], target: [f64; 3]) -> [f32; 3] {
    std::array::from_fn(|i| (gain * (target[i] - grip[i])).clamp(-1.0, 1.0) as f32)
}

fn parts(obs: &[f32]) -> ([f64; 3], [f64; 3], f64) {
    let v = |i: usize| f64::from(obs[i]);
    ([v(0), v(1), v(2)], [v(3), v(4), v(5)], v(9) + v(10))
}

/// One action per observation row, in parallel.
fn act_rows(
    obs: &Batch,
    who: &str,
    action: impl Fn(&[f32]) -> [f32; 4] + Sync,
) -> Result<Batch, ActError> {
    if obs.cols != 25 {
        return Err(format!(
            "{who} needs Fetch observations (25 columns), got {} columns",
            obs.cols
        )
        .into());
    }
    let rows: Vec<[f32; 4]> = (0..obs.rows)
        .into_par_iter()
        .map(|i| action(obs.row(i)))
        .collect();
    Ok(Batch::from_rows(4, &rows))
}

fn fetch_world<'a>(world: &'a dyn World, what: &str) -> Result<&'a FetchWorld, ExpertError> {
    world
        .as_any()
        .downcast_ref::<FetchWorld>()
        .ok_or_else(|| ExpertError::Plan {
            env: world.spec().id.clone(),
            message: format!("the {what} expert needs a Fetch world"),
        })
}

/// The scripted pusher.
#[derive(Debug, Clone)]
pub struct FetchPushExpert {
    goal: [f64; 3],
}

impl FetchPushExpert {
    pub const NAME: &'static str = "pusher";

    /// Fetch worlds with blocked fingers.
    pub fn supports(world: &dyn World) -> bool {
        fetch_world(world, "push").is_ok_and(FetchWorld::block_gripper)
    }

    pub fn new(world: &dyn World) -> Result<Self, ExpertError> {
        Ok(Self {
            goal: fetch_world(world, "push")?.goal(),
        })
    }

    /// The action for one observation.
    pub fn action(&self, obs: &[f32]) -> [f32; 4] {
        let (grip, object, _) = parts(obs);
        let e = [self.goal[0] - object[0], self.goal[1] - object[1]];
        let push_z = object[2];
        let high = push_z + CLEARANCE;
        let mut a = [0f32; 4];
        if norm2(e) < DONE {
            // there: lift clear of the block and stay
            a[..3].copy_from_slice(&toward(grip, [grip[0], grip[1], high]));
            return a;
        }
        // push face-on along one axis: the one whose contact point is nearer the grip
        let contact = |k: usize| {
            let mut c = [object[0], object[1]];
            c[k] -= e[k].signum() * CONTACT;
            c
        };
        let k = (0..2)
            .filter(|&k| e[k].abs() > AXIS_DONE)
            .min_by(|&i, &j| {
                let d = |k: usize| norm2(sub2(contact(k), grip));
                d(i).total_cmp(&d(j))
            })
            .unwrap_or(if e[0].abs() > e[1].abs() { 0 } else { 1 });
        let c = contact(k);
        let other = 1 - k;
        let sign = e[k].signum();
        // how far behind the face the grip is (positive: behind), and its sideways offset
        let behind = -sign * (grip[k] - object[k]) - (CONTACT - 0.01);
        let side = (grip[other] - c[other]).abs();
        if behind > -0.01 && side < 0.01 && grip[2] < push_z + 0.015 {
            // at the face: push until the block is on the goal along this axis
            let mut t = [c[0], c[1], push_z];
            t[k] += sign * (e[k].abs() + 0.005).min(0.03);
            a[..3].copy_from_slice(&toward(grip, t));
        } else if behind > 0.0 {
            // on the right side of the block: straight to the contact point, then down
            let z = if side < 0.01 {
                push_z
            } else {
                grip[2].min(high)
            };
            a[..3].copy_from_slice(&toward(grip, [c[0], c[1], z]));
        } else if grip[2] < high - 0.015 && norm2(sub2([object[0], object[1]], grip)) < 0.1 {
            // beside or beyond the block and low: up first
            a[..3].copy_from_slice(&toward(grip, [grip[0], grip[1], high]));
        } else {
            // over the block to above the contact point
            a[..3].copy_from_slice(&toward(
                grip,
                [c[0], c[1], high.max(grip[2].min(high + 0.05))],
            ));
        }
        a
    }
}

impl Actor for FetchPushExpert {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        act_rows(obs, "the push expert", |o| self.action(o))
    }
}

/// The scripted pick-and-place controller.
#[derive(Debug, Clone)]
pub struct FetchPickPlaceExpert {
    goal: [f64; 3],
}

impl FetchPickPlaceExpert {
    pub const NAME: &'static str = "picker";

    /// Fetch worlds with working fingers.
    pub fn supports(world: &dyn World) -> bool {
        fetch_world(world, "pick-and-place").is_ok_and(|w| !w.block_gripper())
    }

    pub fn new(world: &dyn World) -> Result<Self, ExpertError> {
        Ok(Self {
            goal: fetch_world(world, "pick-and-place")?.goal(),
        })
    }

    /// The action for one observation.
    pub fn action(&self, obs: &[f32]) -> [f32; 4] {
        const OPEN: f32 = 1.0;
        const CLOSE: f32 = -1.0;
        let (grip, object, fingers) = parts(obs);
        let rel = [
            object[0] - grip[0],
            object[1] - grip[1],
            object[2] - grip[2],
        ];
        let xy_err = norm2([rel[0], rel[1]]);
        let mut a = [0f32; 4];
        let in_hand = xy_err < 0.02 && rel[2].abs() < 0.02;
        // closed on the block: the fingers stop at its width; on nothing they close fully
        let holding = in_hand && fingers > 0.03 && fingers < 0.07;
        if holding {
            // carry: move the grip so that the object lands on the goal
            let target = [
                self.goal[0] - rel[0],
                self.goal[1] - rel[1],
                self.goal[2] - rel[2],
            ];
            a[..3].copy_from_slice(&toward_with(CARRY_GAIN, grip, target));
            a[3] = CLOSE;
        } else if in_hand && fingers >= 0.07 {
            // around the block with the fingers open: close, stay put
            a[3] = CLOSE;
        } else if xy_err < 0.012 && fingers >= 0.07 {
            // above the block, open: descend onto it
            a[..3].copy_from_slice(&toward(grip, object));
            a[3] = OPEN;
        } else {
            // open, and go above the block (up first if the grip is low beside it)
            let hover = object[2] + CLEARANCE;
            let low = grip[2] < hover - 0.02;
            let target = if low && xy_err > 0.012 && xy_err < 0.06 {
                [grip[0], grip[1], hover]
            } else {
                [object[0], object[1], grip[2].max(hover)]
            };
            a[..3].copy_from_slice(&toward(grip, target));
            a[3] = OPEN;
        }
        a
    }
}

impl Actor for FetchPickPlaceExpert {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn act(&mut self, obs: &Batch) -> Result<Batch, ActError> {
        act_rows(obs, "the pick-and-place expert", |o| self.action(o))
    }
}
