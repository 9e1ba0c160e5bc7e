//! The radio channel: who hears whom at an event (SPEC 3). Both engines ask this module, so the
//! rule exists once: the local engine with its robots' own positions, the swarm's world with the
//! true ones (the two are equal at every event, which the local engine checks in debug builds).
//! Link-loss models belong here.

use crate::env::Env;
use crate::geom::Point;

/// Writes to `out` (cleared first) the robots other than `decider`, of `robots`, whose position
/// `position(k)` is within the comm range of `here`, the decider's position, in ascending order.
/// `position(k)` is `None` for a robot that has failed (SPEC 7.3): it is in nobody's range.
pub fn peers_in_range(
    env: &Env,
    decider: usize,
    robots: usize,
    here: Point,
    position: impl Fn(usize) -> Option<Point>,
    out: &mut Vec<usize>,
) {
    out.clear();
    out.extend(
        (0..robots)
            .filter(|&k| k != decider && position(k).is_some_and(|p| env.in_comm_range(here, p))),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preset::Preset;

    #[test]
    fn peers_are_the_others_within_range_in_order() {
        let mut s = Preset::Bigcam.generate(5, 4, 0);
        s.comm_range = Some(0.25);
        let env = Env::new(&s);
        let at = [
            Point::new(0.0, 0.0),
            Point::new(0.2, 0.0),
            Point::new(0.3, 0.0),
            Point::new(0.0, 0.25),
        ];
        let mut out = vec![7];
        peers_in_range(&env, 0, 4, at[0], |k| Some(at[k]), &mut out);
        assert_eq!(out, vec![1, 3], "0.3 km is out of range, 0.25 km is in");
        peers_in_range(&env, 0, 4, at[0], |k| (k != 3).then_some(at[k]), &mut out);
        assert_eq!(out, vec![1], "a failed robot is in nobody's range");
        s.comm_range = None;
        let env = Env::new(&s);
        peers_in_range(&env, 2, 4, at[2], |k| Some(at[k]), &mut out);
        assert_eq!(
            out,
            vec![0, 1, 3],
            "unlimited range: everyone but the decider"
        );
    }
}
