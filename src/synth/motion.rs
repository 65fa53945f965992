//! Where people go: actors walk, run, stop and turn between waypoints across the area, passing close
//! to each other and in and out of the cameras' views; bystanders (the paper's camera holders) stand
//! or drift at the edges. Simulated at a fine fixed step; poses at any instant by interpolation.

use super::body::{Body, PoseState};
use super::rng::Rng;
use std::f64::consts::{PI, TAU};

/// Simulation steps per second.
pub const SIM_HZ: f64 = 240.0;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Role {
    Actor,
    Bystander,
}

/// One simulated person: body and pose at every simulation step.
#[derive(Debug, Clone)]
pub struct Person {
    pub role: Role,
    pub body: Body,
    pub states: Vec<PoseState>,
}

impl Person {
    /// The pose at time `t` seconds (linear interpolation; the phase unwrapped).
    pub fn at(&self, t: f64) -> PoseState {
        let x = (t * SIM_HZ).clamp(0.0, (self.states.len() - 1) as f64);
        let i = (x.floor() as usize).min(self.states.len() - 2);
        let a = x - i as f64;
        let (p, q) = (&self.states[i], &self.states[i + 1]);
        let dh = wrap(q.heading - p.heading);
        PoseState {
            x: p.x + a * (q.x - p.x),
            y: p.y + a * (q.y - p.y),
            heading: p.heading + a * dh,
            speed: p.speed + a * (q.speed - p.speed),
            phase: p.phase + a * (q.phase - p.phase),
        }
    }
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

#[derive(Clone, Copy)]
enum Mode {
    Walk,
    Run,
    Stop,
}

struct Agent {
    s: PoseState,
    mode: Mode,
    timer: f64,
    target: (f64, f64),
    target_speed: f64,
    home: (f64, f64),
}

fn waypoint(rng: &mut Rng, radius: f64) -> (f64, f64) {
    // some waypoints lie past the area's edge: people leave and re-enter views
    let r = radius * 1.15 * rng.f64().sqrt();
    let a = rng.range(0.0, TAU);
    (r * a.cos(), r * a.sin())
}

/// Simulates `actors` + `bystanders` people for `duration` seconds in a disk of `radius` metres;
/// bystanders stand near the given spots (beside the cameras).
pub fn simulate(
    rng: &mut Rng,
    actors: usize,
    bystander_spots: &[(f64, f64)],
    radius: f64,
    duration: f64,
) -> Vec<Person> {
    let steps = (duration * SIM_HZ).ceil() as usize + 2;
    let dt = 1.0 / SIM_HZ;
    let n = actors + bystander_spots.len();
    let bodies: Vec<Body> = (0..n).map(|_| Body::random(rng)).collect();
    let mut agents: Vec<Agent> = (0..n)
        .map(|i| {
            let (x, y, home) = if i < actors {
                // spread the starts so nobody begins inside somebody else
                let a = TAU * i as f64 / actors as f64 + rng.range(-0.2, 0.2);
                let r = radius * rng.range(0.2, 0.9);
                (r * a.cos(), r * a.sin(), (0.0, 0.0))
            } else {
                let (hx, hy) = bystander_spots[i - actors];
                (hx, hy, (hx, hy))
            };
            let heading = if i < actors { rng.range(0.0, TAU) } else { (-y).atan2(-x) };
            let s = PoseState { x, y, heading, speed: 0.0, phase: rng.range(0.0, TAU) };
            Agent { s, mode: Mode::Stop, timer: rng.range(0.0, 1.0), target: (x, y), target_speed: 0.0, home }
        })
        .collect();
    let mut tracks: Vec<Vec<PoseState>> = vec![Vec::with_capacity(steps); n];
    for _ in 0..steps {
        for (i, a) in agents.iter_mut().enumerate() {
            let actor = i < actors;
            a.timer -= dt;
            if actor {
                let dist = ((a.target.0 - a.s.x).powi(2) + (a.target.1 - a.s.y).powi(2)).sqrt();
                if a.timer <= 0.0 || (dist < 0.3 && !matches!(a.mode, Mode::Stop)) {
                    let u = rng.f64();
                    (a.mode, a.target_speed, a.timer) = if u < 0.55 {
                        (Mode::Walk, rng.range(1.0, 1.7), rng.range(2.0, 6.0))
                    } else if u < 0.75 {
                        (Mode::Run, rng.range(2.4, 3.4), rng.range(1.0, 2.5))
                    } else {
                        (Mode::Stop, 0.0, rng.range(0.5, 2.5))
                    };
                    if !matches!(a.mode, Mode::Stop) {
                        a.target = waypoint(rng, radius);
                    }
                }
                let desired = if matches!(a.mode, Mode::Stop) {
                    // turning on the spot while stopped
                    a.s.heading + 0.8 * (a.timer * 1.3).sin() * dt * 3.0
                } else {
                    (a.target.1 - a.s.y).atan2(a.target.0 - a.s.x)
                };
                let max_turn = if matches!(a.mode, Mode::Run) { 2.0 } else { 3.0 } * dt;
                a.s.heading += wrap(desired - a.s.heading).clamp(-max_turn, max_turn);
            } else {
                // bystanders stand, shift their weight and look around
                a.target_speed = 0.0;
                let look = (-a.home.1).atan2(-a.home.0) + 0.6 * (a.timer * 0.21).sin();
                a.s.heading += wrap(look - a.s.heading).clamp(-dt, dt);
            }
            let acc = 2.5 * dt;
            a.s.speed += (a.target_speed - a.s.speed).clamp(-acc, acc);
            a.s.phase += TAU * (0.9 + 0.3 * a.s.speed) * dt * (a.s.speed > 0.05) as i32 as f64;
            a.s.x += a.s.speed * a.s.heading.cos() * dt;
            a.s.y += a.s.speed * a.s.heading.sin() * dt;
            if !actor {
                // a slow drift around the spot
                a.s.x += 0.02 * dt * (a.timer * 0.37).cos();
                a.s.y += 0.02 * dt * (a.timer * 0.29).sin();
            }
        }
        // bodies do not pass through each other: a soft push apart below 0.5 m
        for i in 0..n {
            for j in (i + 1)..n {
                let (dx, dy) = (agents[j].s.x - agents[i].s.x, agents[j].s.y - agents[i].s.y);
                let d = (dx * dx + dy * dy).sqrt().max(1e-6);
                if d < 0.5 {
                    let push = 0.5 * (0.5 - d) * 4.0 * dt / d;
                    agents[i].s.x -= dx * push;
                    agents[i].s.y -= dy * push;
                    agents[j].s.x += dx * push;
                    agents[j].s.y += dy * push;
                }
            }
        }
        for (t, a) in tracks.iter_mut().zip(&agents) {
            t.push(a.s);
        }
    }
    bodies
        .into_iter()
        .zip(tracks)
        .enumerate()
        .map(|(i, (body, states))| Person {
            role: if i < actors { Role::Actor } else { Role::Bystander },
            body,
            states,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actors_move_and_bystanders_stay() {
        let mut rng = Rng::new(5);
        let people = simulate(&mut rng, 6, &[(6.0, 0.0), (0.0, -6.0)], 4.0, 20.0);
        assert_eq!(people.len(), 8);
        for p in &people {
            let travelled: f64 =
                p.states.windows(2).map(|w| ((w[1].x - w[0].x).powi(2) + (w[1].y - w[0].y).powi(2)).sqrt()).sum();
            match p.role {
                Role::Actor => assert!(travelled > 5.0, "{travelled}"),
                Role::Bystander => assert!(travelled < 0.5, "{travelled}"),
            }
            // nobody leaves far beyond the area
            assert!(p.states.iter().all(|s| (s.x * s.x + s.y * s.y).sqrt() < 7.0));
        }
        let any_fast = people.iter().any(|p| p.states.iter().any(|s| s.speed > 2.3));
        let any_stop = people.iter().filter(|p| p.role == Role::Actor).any(|p| p.states.iter().any(|s| s.speed < 0.01));
        assert!(any_fast && any_stop);
    }
}
