//! The execution decoder: `a = s1 * a_RL + s2 * a_LM` with `(s1, s2)` normalised, and the ageing of a
//! language result in realtime mode (its weight halves every `half_life` seconds, so a stale a_LM
//! fades into RLNM-only control instead of steering on old information), and the acceleration limit
//! that keeps the fused command from jumping between the two proposals.

use crowdsim::Vec2;

/// `(s1, s2)` scaled to sum to one; invalid or all-zero weights fall back to RLNM only.
pub fn normalise(weights: [f64; 2]) -> [f64; 2] {
    let [s1, s2] = weights;
    if !(s1.is_finite() && s2.is_finite()) || s1 < 0.0 || s2 < 0.0 || s1 + s2 <= 0.0 {
        return [1.0, 0.0];
    }
    [s1 / (s1 + s2), s2 / (s1 + s2)]
}

/// The weights after a language result has aged `age_s` seconds: a_LM's share decays by half every
/// `half_life_s`, and what it loses goes to a_RL.
pub fn aged(weights: [f64; 2], age_s: f64, half_life_s: f64) -> [f64; 2] {
    let [_, s2] = normalise(weights);
    let decay = if half_life_s > 0.0 && age_s > 0.0 { 0.5f64.powf(age_s / half_life_s) } else { 1.0 };
    let s2 = s2 * decay;
    [1.0 - s2, s2]
}

/// The fused proposal.
pub fn fuse(a_rl: Vec2, a_lm: Vec2, weights: [f64; 2]) -> Vec2 {
    let [s1, s2] = normalise(weights);
    a_rl * s1 + a_lm * s2
}

/// `proposal`, moved no further than `max_accel * dt` from the robot's current velocity (a limit
/// of 0 or less leaves it as is). Smooths the switching between two proposals; the safety filter,
/// which runs after, may still stop the robot at once.
pub fn limit_acceleration(proposal: Vec2, current: Vec2, max_accel: f64, dt: f64) -> Vec2 {
    if !(max_accel > 0.0 && dt > 0.0 && current.iter().all(|c| c.is_finite())) {
        return proposal;
    }
    current + crowdsim::geometry::clamp_norm(proposal - current, max_accel * dt)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_are_normalised_and_bad_ones_fall_back_to_the_rl_policy() {
        assert_eq!(normalise([2.0, 2.0]), [0.5, 0.5]);
        assert_eq!(normalise([f64::NAN, 1.0]), [1.0, 0.0]);
        assert_eq!(normalise([0.0, 0.0]), [1.0, 0.0]);
        assert_eq!(normalise([-1.0, 2.0]), [1.0, 0.0]);
    }

    #[test]
    fn a_language_result_loses_half_its_weight_per_half_life() {
        let w = aged([0.2, 0.8], 1.0, 1.0);
        assert!((w[1] - 0.4).abs() < 1e-12 && (w[0] - 0.6).abs() < 1e-12);
        let fresh = aged([0.2, 0.8], 0.0, 1.0);
        assert!((fresh[0] - 0.2).abs() < 1e-12 && (fresh[1] - 0.8).abs() < 1e-12);
    }

    #[test]
    fn a_command_changes_the_velocity_by_at_most_the_acceleration_limit() {
        let v = limit_acceleration(Vec2::new(1.0, 0.0), Vec2::new(0.0, 0.0), 2.0, 0.25);
        assert!((v - Vec2::new(0.5, 0.0)).norm() < 1e-12);
        let near = limit_acceleration(Vec2::new(0.3, 0.1), Vec2::new(0.2, 0.0), 2.0, 0.25);
        assert!((near - Vec2::new(0.3, 0.1)).norm() < 1e-12, "small changes pass");
        assert_eq!(limit_acceleration(Vec2::new(1.0, 0.0), Vec2::zeros(), 0.0, 0.25), Vec2::new(1.0, 0.0));
    }

    #[test]
    fn fusion_is_the_weighted_sum() {
        let a = fuse(Vec2::new(1.0, 0.0), Vec2::new(0.0, 1.0), [3.0, 1.0]);
        assert!((a - Vec2::new(0.75, 0.25)).norm() < 1e-12);
    }
}
