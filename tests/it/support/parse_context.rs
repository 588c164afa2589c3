//! The episode a guidance-parser test speaks in: three landmarks, a latest observation that sees
//! the user, and the two starting guidances (heading somewhere, following the user). Shared by
//! the phrasing tables and the hand-written sentence set so both read sentences in one world.

use std::collections::BTreeMap;

use crowdsim::{Guidance, GuidancePatch, HumanState, Observation, Point, RobotState, Task};
use salm::guidance::offline::OfflineParser;
use salm::guidance::{ParseContext, ParseOutcome};

/// The tracking id of the person talking to the robot.
pub const USER: u32 = 7;
/// Where the latest observation sees the user.
pub const USER_AT: Point = Point::new(1.0, 2.0);

pub fn landmarks() -> BTreeMap<String, Point> {
    BTreeMap::from([
        ("door".to_string(), Point::new(4.0, 5.0)),
        ("main_exit".to_string(), Point::new(-5.0, 0.0)),
        ("kitchen".to_string(), Point::new(0.0, -6.0)),
    ])
}

/// The robot at (0, -4), a passer-by and the user `user_id` at `USER_AT`.
pub fn observation(user_id: u32) -> Observation {
    let human = |id, p: Point| HumanState { id, px: p.x, py: p.y, vx: 0.0, vy: 0.0, radius: 0.3 };
    Observation {
        t: 3.0,
        robot: RobotState { px: 0.0, py: -4.0, vx: 0.0, vy: 0.0, radius: 0.3, theta: None },
        humans: vec![human(3, Point::new(-2.0, 1.0)), human(user_id, USER_AT)],
        user_id: Some(user_id),
    }
}

pub fn parse_with(
    text: &str,
    current: &Guidance,
    marks: &BTreeMap<String, Point>,
    history: &[Guidance],
    obs: Option<&Observation>,
) -> ParseOutcome {
    OfflineParser::new().parse_now(
        text,
        current,
        ParseContext { landmarks: marks, history, observation: obs },
    )
}

/// `text` against `current` with the landmarks, no history and the user in sight.
pub fn parse(text: &str, current: &Guidance) -> ParseOutcome {
    parse_with(text, current, &landmarks(), &[], Some(&observation(USER)))
}

/// A P2P guidance already heading somewhere, so a new goal shows in the patch.
pub fn p2p() -> Guidance {
    with(
        Guidance::default_for(Task::P2p),
        GuidancePatch { goal: Some(Point::new(1.0, 1.0)), ..Default::default() },
    )
}

/// Following the user.
pub fn hf() -> Guidance {
    with(Guidance::default_for(Task::Hf), GuidancePatch { user_id: Some(USER), ..Default::default() })
}

pub fn with(g: Guidance, patch: GuidancePatch) -> Guidance {
    g.apply(&patch).unwrap().0
}
