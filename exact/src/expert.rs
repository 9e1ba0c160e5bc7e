//! The online expert's episode as a plan: the warm start of the solver, and the floor under it.

use mrta_common::env::Env;
use mrta_common::local::{LocalEngine, Quiet};
use mrta_common::robot::RobotBrain;

use crate::plan::Stop;

/// The expert's episode (BiG-MRTA, local engine, the scenario's comm range, run seed `seed`):
/// its tasks done, and its executed routes as plan stops with what the world delivered at each
/// arrival. A leg still under way when the episode ends is left out (it delivers nothing).
pub fn expert_routes(env: &Env, seed: u64) -> (usize, Vec<Vec<Stop>>) {
    let mut engine = LocalEngine::new(env, RobotBrain::experts(env, seed));
    let mut routes: Vec<Vec<Stop>> = vec![Vec::new(); env.robots as usize];
    // The stop each robot is travelling to, if any.
    let mut heading: Vec<Option<Stop>> = vec![None; env.robots as usize];
    while let Some(ev) = engine.begin_event() {
        let k = ev.robot as usize;
        if let Some(mut s) = heading[k].take() {
            s.deliver = ev.task_arrival.map_or(0, |a| a.delivered);
            routes[k].push(s);
        }
        engine.finish_event(&ev, &mut Quiet);
        if let Some(target) = engine.world.robots[k].target {
            let node = match target {
                mrta_common::env::Target::Depot => 0,
                mrta_common::env::Target::Task(i) => i,
            };
            heading[k] = Some(Stop {
                node,
                arrive: engine.world.robots[k].leg.arrival,
                deliver: 0,
            });
        }
    }
    (engine.world.tasks_done(), routes)
}

/// `routes` with every visit that delivers nothing left out, and with depot stops that refill
/// nothing (the first stop at the depot, a depot stop right after another) left out too;
/// arrivals recomputed as the earliest. The useful part of a plan: what the solver starts from.
pub fn useful(env: &Env, routes: &[Vec<Stop>]) -> Vec<Vec<Stop>> {
    let mut out: Vec<Vec<Stop>> = routes
        .iter()
        .map(|route| {
            let mut kept: Vec<Stop> = Vec::new();
            for s in route {
                if s.node != 0 && s.deliver == 0 {
                    continue;
                }
                let at_depot = kept.last().is_none_or(|l| l.node == 0);
                if s.node == 0 && at_depot {
                    continue;
                }
                kept.push(*s);
            }
            kept
        })
        .collect();
    crate::plan::earliest_arrivals(env, &mut out);
    out
}
