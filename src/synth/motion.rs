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
    /// Intervals (s) during which the person is away from the area — out of every view — having
    /// walked out past its edge; they come back in somewhere else.
    pub away: Vec<(f64, f64)>,
}

impl Person {
    /// Whether the person is in the area (not away) at time `t`.
    pub fn present(&self, t: f64) -> bool {
        !self.away.iter().any(|&(a, b)| t >= a && t < b)
    }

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
    /// Scheduled absences still to come: (time to start leaving, seconds away).
    leaves: Vec<(f64, f64)>,
    leaving: Option<Leaving>,
    away: Vec<(f64, f64)>,
}

/// An actor on the way out of the area (or already out of it, until `back`).
struct Leaving {
    exit_angle: f64,
    away_for: f64,
    /// Gave up walking and left from wherever they are (a slow leaver must not walk forever).
    deadline: f64,
    back: Option<f64>,
}

/// Absence plan: `per_actor` absences of `seconds` each (drawn per absence), spread over the take.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Absences {
    pub per_actor: usize,
    pub seconds: (f64, f64),
}

impl Absences {
    pub const NONE: Absences = Absences { per_actor: 0, seconds: (3.0, 10.0) };
}

/// When each actor sets off for the edge and how long they stay away: one absence in each of
/// `per_actor` equal slots of the take (after the first 2 s), the take's end allowed to cut one.
fn plan_absences(rng: &mut Rng, plan: &Absences, duration: f64) -> Vec<(f64, f64)> {
    let k = plan.per_actor;
    if k == 0 {
        return Vec::new();
    }
    let slot = (duration - 2.0).max(1.0) / k as f64;
    (0..k)
        .map(|i| {
            let away = rng.range(plan.seconds.0, plan.seconds.1);
            let start = 2.0 + slot * i as f64 + rng.range(0.0, (slot - away - 6.0).max(0.1));
            (start, away)
        })
        .collect()
}

fn waypoint(rng: &mut Rng, radius: f64) -> (f64, f64) {
    // some waypoints lie past the area's edge: people leave and re-enter views
    let r = radius * 1.15 * rng.f64().sqrt();
    let a = rng.range(0.0, TAU);
    (r * a.cos(), r * a.sin())
}

/// Simulates `actors` + `bystanders` people for `duration` seconds in a disk of `radius` metres;
/// bystanders stand near the given spots (beside the cameras).
/// Actors with `absences` walk out past the area's edge at their scheduled times, are away (out of
/// every view) for a while, and come back in through another part of the edge.
pub fn simulate(
    rng: &mut Rng,
    actors: usize,
    bystander_spots: &[(f64, f64)],
    radius: f64,
    duration: f64,
    absences: &Absences,
    absence_rng: &mut Rng,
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
            let timer = rng.range(0.0, 1.0);
            let leaves = if i < actors { plan_absences(absence_rng, absences, duration) } else { Vec::new() };
            Agent {
                s,
                mode: Mode::Stop,
                timer,
                target: (x, y),
                target_speed: 0.0,
                home,
                leaves,
                leaving: None,
                away: Vec::new(),
            }
        })
        .collect();
    let exit_r = radius * 1.3;
    let mut tracks: Vec<Vec<PoseState>> = vec![Vec::with_capacity(steps); n];
    for step in 0..steps {
        let now = step as f64 * dt;
        for (i, a) in agents.iter_mut().enumerate() {
            let actor = i < actors;
            a.timer -= dt;
            if actor && absence_step(a, now, exit_r, absence_rng) {
                continue;
            }
            if actor {
                let dist = ((a.target.0 - a.s.x).powi(2) + (a.target.1 - a.s.y).powi(2)).sqrt();
                if a.leaving.is_some() {
                    // on the way out: walk briskly to the exit, whatever the plan was
                    (a.mode, a.target_speed) = (Mode::Walk, a.target_speed.max(1.4));
                    a.timer = 1.0;
                } else if a.timer <= 0.0 || (dist < 0.3 && !matches!(a.mode, Mode::Stop)) {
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
                if agents[i].is_away() || agents[j].is_away() {
                    continue;
                }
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
        .zip(agents)
        .enumerate()
        .map(|(i, ((body, states), agent))| Person {
            role: if i < actors { Role::Actor } else { Role::Bystander },
            body,
            states,
            away: agent.away,
        })
        .collect()
}

impl Agent {
    fn is_away(&self) -> bool {
        self.leaving.as_ref().is_some_and(|l| l.back.is_some())
    }
}

/// An actor's absences: sets off for an exit at the scheduled time, vanishes at the edge (or at
/// the deadline), reappears after the absence at another part of the edge heading in. Returns
/// whether the actor is away this step (nothing else moves them).
fn absence_step(a: &mut Agent, now: f64, exit_r: f64, rng: &mut Rng) -> bool {
    if a.leaving.is_none() {
        if let Some(&(start, away_for)) = a.leaves.first() {
            if now >= start {
                a.leaves.remove(0);
                // the nearest part of the edge, give or take
                let exit_angle = a.s.y.atan2(a.s.x) + rng.range(-0.6, 0.6);
                a.target = (exit_r * exit_angle.cos(), exit_r * exit_angle.sin());
                a.leaving = Some(Leaving { exit_angle, away_for, deadline: now + 8.0, back: None });
            }
        }
        return false;
    }
    let l = a.leaving.as_mut().expect("leaving");
    match l.back {
        None => {
            let r = (a.s.x * a.s.x + a.s.y * a.s.y).sqrt();
            if r >= exit_r - 0.3 || now >= l.deadline {
                l.back = Some(now + l.away_for);
                l.exit_angle = a.s.y.atan2(a.s.x);
                a.away.push((now, now + l.away_for));
                a.s.speed = 0.0;
                return true;
            }
            false
        }
        Some(back) if now < back => true,
        Some(_) => {
            // back in through another part of the edge, as far round as a walk outside the area
            // (1.5 m/s) allows in the time away, at least half that
            let reach = (1.5 * l.away_for / exit_r).min(PI);
            let side = if rng.chance(0.5) { 1.0 } else { -1.0 };
            let angle = l.exit_angle + side * rng.range(0.5 * reach, reach);
            a.leaving = None;
            a.s.x = exit_r * angle.cos();
            a.s.y = exit_r * angle.sin();
            a.s.heading = (-a.s.y).atan2(-a.s.x);
            let inner = exit_r / 1.3 * 0.6 * rng.f64().sqrt();
            let b = rng.range(0.0, TAU);
            a.target = (inner * b.cos(), inner * b.sin());
            (a.mode, a.target_speed, a.timer) = (Mode::Walk, rng.range(1.0, 1.7), 6.0);
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actors_move_and_bystanders_stay() {
        let mut rng = Rng::new(5);
        let people = simulate(&mut rng, 6, &[(6.0, 0.0), (0.0, -6.0)], 4.0, 20.0, &Absences::NONE, &mut Rng::new(1));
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
        assert!(people.iter().all(|p| p.away.is_empty() && p.present(5.0)));
        let any_fast = people.iter().any(|p| p.states.iter().any(|s| s.speed > 2.3));
        let any_stop = people.iter().filter(|p| p.role == Role::Actor).any(|p| p.states.iter().any(|s| s.speed < 0.01));
        assert!(any_fast && any_stop);
    }

    #[test]
    fn absent_actors_leave_past_the_edge_and_come_back_elsewhere() {
        let plan = Absences { per_actor: 2, seconds: (3.0, 6.0) };
        let people = simulate(&mut Rng::new(9), 5, &[(6.0, 0.0)], 4.0, 40.0, &plan, &mut Rng::new(10));
        let mut edge_exits = 0;
        for p in &people {
            if p.role == Role::Bystander {
                assert!(p.away.is_empty());
                continue;
            }
            assert_eq!(p.away.len(), 2, "{:?}", p.away);
            for &(a, b) in &p.away {
                assert!((3.0..=6.0 + 1e-9).contains(&(b - a)), "{a}..{b}");
                assert!(!p.present(a + 0.5 * (b - a)) && p.present(b + 0.1) && p.present(a - 0.1));
                let (out, back) = (p.at(a), p.at(b + 1.0 / SIM_HZ));
                // they left from the edge and came back through another part of it
                edge_exits += (out.x.hypot(out.y) > 4.9) as usize;
                assert!(back.x.hypot(back.y) > 4.5, "back at {back:?}");
                // somewhere else, but no further than a walk round the outside could take them
                let apart = (back.x - out.x).hypot(back.y - out.y);
                assert!(apart > 1.0 && apart < 1.5 * (b - a) + 1.0, "came back {apart} m from where they left");
            }
            assert!(p.away[0].1 <= p.away[1].0);
        }
        // walking out, not vanishing mid-area (the deadline is for the rare slow leaver)
        assert!(edge_exits >= 9, "{edge_exits} of 10 left from the edge");
    }
}
