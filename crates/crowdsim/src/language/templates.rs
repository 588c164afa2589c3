//! The sentence templates of the language events: what each template's parts change and the
//! phrasings that say it. Pure data plus the small types that describe it; `super` samples from
//! these and builds the ground truth.

use crate::guidance::Task;

/// What a part of a template contributes. Parts with a slot fill it in the phrasing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Part {
    /// `{goal}`: a sampled goal written as "(2.5, -4.0)" or "2.5, -4".
    Goal,
    /// `{xy}`: a sampled goal written as "x 2.5 y -4".
    GoalXy,
    /// `{pair}`: a sampled goal written bare, "2.5 -4" (only after "to").
    GoalPair,
    /// `{place}`: a landmark at least `MIN_GOAL_DISTANCE_M` away, as the goal.
    Place,
    /// `{dest}`: where the user is heading in HF; says nothing the robot must obey.
    Dest,
    /// `{d}`: an absolute social distance.
    Social,
    /// `{v}`: an absolute speed limit.
    Speed,
    /// `{f}`: an absolute follow distance.
    Follow,
    MoreRoom,
    Closer,
    Slower,
    Faster,
    PedestriansFirst,
    RobotFirst,
    FollowCloser,
    FollowFarther,
}

impl Part {
    pub(super) fn slot(self) -> Option<&'static str> {
        Some(match self {
            Part::Goal => "{goal}",
            Part::GoalXy => "{xy}",
            Part::GoalPair => "{pair}",
            Part::Place => "{place}",
            Part::Dest => "{dest}",
            Part::Social => "{d}",
            Part::Speed => "{v}",
            Part::Follow => "{f}",
            _ => return None,
        })
    }
}

pub(super) struct Template {
    pub(super) name: &'static str,
    /// `None`: fits both tasks.
    pub(super) task: Option<Task>,
    pub(super) parts: &'static [Part],
    pub(super) phrasings: &'static [&'static str],
}

pub(super) use Part::*;

pub(super) const fn t(
    name: &'static str,
    task: Option<Task>,
    parts: &'static [Part],
    phrasings: &'static [&'static str],
) -> Template {
    Template { name, task, parts, phrasings }
}

pub(super) const P2P: Option<Task> = Some(Task::P2p);
pub(super) const HF: Option<Task> = Some(Task::Hf);

pub(super) const REQUESTS_P2P: &[Template] = &[
    t(
        "request_p2p_coords",
        P2P,
        &[Goal],
        &[
            "Please bring this to {goal}.",
            "Could you take this to {goal}?",
            "Deliver this to {goal}, please.",
            "Go to {goal}.",
        ],
    ),
    t("request_p2p_xy", P2P, &[GoalXy], &["Head to {xy}.", "Go to {xy}, please.", "Please drive to {xy}."]),
    t(
        "request_p2p_pair",
        P2P,
        &[GoalPair],
        &["Navigate to {pair}.", "Go to {pair} please.", "Move to {pair}."],
    ),
    t(
        "request_p2p_place",
        P2P,
        &[Place],
        &[
            "Take the parcel to the {place}.",
            "Please go to the {place}.",
            "Bring this over to the {place}.",
            "Could you deliver this to the {place}?",
        ],
    ),
    t(
        "request_p2p_coords_distance",
        P2P,
        &[Goal, Social],
        &[
            "Go to {goal} and keep at least {d} from people.",
            "Take this to {goal}; stay {d} away from pedestrians.",
            "Please bring this to {goal}, and give people at least {d} of space.",
        ],
    ),
    t(
        "request_p2p_coords_speed",
        P2P,
        &[Goal, Speed],
        &[
            "Bring this to {goal} at {v}.",
            "Go to {goal}, but no faster than {v}.",
            "Head to {goal} with a speed limit of {v}.",
        ],
    ),
    t(
        "request_p2p_coords_pedestrians_first",
        P2P,
        &[Goal, PedestriansFirst],
        &[
            "Go to {goal} and let pedestrians go first.",
            "Take this to {goal}; always give way to people.",
            "Please head to {goal} and yield to pedestrians.",
        ],
    ),
    t(
        "request_p2p_place_robot_first",
        P2P,
        &[Place, RobotFirst],
        &["Go to the {place}, you have priority.", "Head to the {place}; you have the right of way."],
    ),
    t(
        "request_p2p_place_distance_speed",
        P2P,
        &[Place, Social, Speed],
        &[
            "Take this to the {place}, keep {d} from people and go no faster than {v}.",
            "Go to the {place}, stay {d} away from people and limit your speed to {v}.",
        ],
    ),
];

pub(super) const REQUESTS_HF: &[Template] = &[
    t(
        "request_hf_follow",
        HF,
        &[],
        &["Follow me.", "Please follow me.", "Come with me.", "Follow me, please."],
    ),
    t(
        "request_hf_follow_to_place",
        HF,
        &[Dest],
        &["Follow me to the {dest}.", "Please follow me to the {dest}.", "Come with me to the {dest}."],
    ),
    t(
        "request_hf_follow_distance",
        HF,
        &[Dest, Follow],
        &[
            "Follow me to the {dest} and stay about {f} behind.",
            "Follow me to the {dest}, and stay {f} behind me.",
            "Follow me to the {dest}; keep {f} back.",
        ],
    ),
    t(
        "request_hf_follow_social",
        HF,
        &[Social],
        &["Follow me and keep {d} from people.", "Follow me; give other people at least {d}."],
    ),
    t(
        "request_hf_follow_speed",
        HF,
        &[Speed],
        &["Follow me, but don't go faster than {v}.", "Follow me at no more than {v}."],
    ),
    t(
        "request_hf_follow_pedestrians_first",
        HF,
        &[PedestriansFirst],
        &[
            "Follow me and let pedestrians go first.",
            "Follow me; give way to other people.",
            "Follow me and yield to pedestrians.",
        ],
    ),
    t(
        "request_hf_follow_robot_first",
        HF,
        &[RobotFirst],
        &["Follow me; you have priority.", "Follow me, you have the right of way."],
    ),
    t(
        "request_hf_follow_distance_social",
        HF,
        &[Follow, Social],
        &[
            "Follow me, stay {f} behind and keep {d} from people.",
            "Follow me at {f} and keep {d} away from pedestrians.",
        ],
    ),
    t(
        "request_hf_walk_behind",
        HF,
        &[Follow],
        &["Walk behind me, about {f} back.", "Stay with me, about {f} behind."],
    ),
];

pub(super) const FEEDBACK: &[Template] = &[
    t(
        "feedback_goal_coords",
        P2P,
        &[Goal],
        &[
            "Actually, go to {goal} instead.",
            "Change of plan: head to {goal}.",
            "New destination: {goal}.",
            "Please go to {xy} instead.",
        ],
    ),
    t(
        "feedback_goal_place",
        P2P,
        &[Place],
        &[
            "Go to the {place} instead.",
            "Actually, take it to the {place}.",
            "Change of plan: the {place}, please.",
        ],
    ),
    t(
        "feedback_social_absolute",
        None,
        &[Social],
        &[
            "Keep at least {d} from people.",
            "Stay {d} away from pedestrians.",
            "Please keep a distance of {d} from others.",
        ],
    ),
    t(
        "feedback_social_more",
        None,
        &[MoreRoom],
        &[
            "Give people more room.",
            "Keep more distance from people.",
            "You're too close to people.",
            "Please give pedestrians more space.",
        ],
    ),
    t(
        "feedback_social_closer",
        None,
        &[Closer],
        &[
            "You can come closer to people.",
            "You can get a bit closer to pedestrians.",
            "No need to keep so much distance from people.",
        ],
    ),
    t(
        "feedback_speed_absolute",
        None,
        &[Speed],
        &[
            "Don't go faster than {v}.",
            "Limit your speed to {v}.",
            "Max speed {v}, please.",
            "Keep your speed under {v}.",
        ],
    ),
    t(
        "feedback_speed_slower",
        None,
        &[Slower],
        &["Slow down.", "Please go slower.", "Not so fast.", "You're going too fast."],
    ),
    t(
        "feedback_speed_faster",
        None,
        &[Faster],
        &["Speed up.", "You can go faster.", "Hurry up a bit.", "Please go a little quicker."],
    ),
    t(
        "feedback_pedestrians_first",
        None,
        &[PedestriansFirst],
        &[
            "Let pedestrians go first.",
            "Please give way to people.",
            "Yield to pedestrians.",
            "People have priority over you.",
        ],
    ),
    t(
        "feedback_robot_first",
        None,
        &[RobotFirst],
        &["You have priority.", "You have the right of way.", "You don't need to give way to people."],
    ),
    t(
        "feedback_follow_distance",
        HF,
        &[Follow],
        &["Stay {f} behind me.", "Keep {f} back.", "Follow at {f}.", "Drop back to {f} behind me."],
    ),
    t("feedback_follow_closer", HF, &[FollowCloser], &["Stay closer to me.", "Come a bit closer to me."]),
    t(
        "feedback_follow_farther",
        HF,
        &[FollowFarther],
        &["Give me more room.", "Stay further back.", "Stay farther back, please."],
    ),
    t(
        "feedback_slower_more_room",
        None,
        &[Slower, MoreRoom],
        &["Slow down and give people more room.", "Go slower and keep more distance from pedestrians."],
    ),
    t(
        "feedback_distance_speed",
        None,
        &[Social, Speed],
        &[
            "Keep {d} from people and go no faster than {v}.",
            "Stay {d} away from pedestrians, and limit your speed to {v}.",
        ],
    ),
    t(
        "feedback_goal_pedestrians_first",
        P2P,
        &[Goal, PedestriansFirst],
        &["Go to {goal} instead and let pedestrians go first.", "Head to {goal} now; give way to people."],
    ),
    t(
        "feedback_follow_distance_social",
        HF,
        &[Follow, Social],
        &[
            "Stay {f} behind me and keep {d} from people.",
            "Keep {f} back, and stay {d} away from pedestrians.",
        ],
    ),
];

/// Values a sentence may name. Each is exactly representable with one decimal.
pub(super) const SOCIAL_VALUES: &[f64] = &[0.5, 0.8, 1.0, 1.2, 1.5, 2.0];
pub(super) const SPEED_VALUES: &[f64] = &[0.3, 0.5, 0.6, 0.8, 1.0, 1.2, 1.5];
pub(super) const FOLLOW_VALUES: &[f64] = &[0.5, 1.0, 1.5, 2.0, 2.5];
/// Where an HF user may say they are heading when the episode names no landmarks.
pub(super) const GENERIC_DESTINATIONS: &[&str] = &["exit", "lift", "kitchen", "reception"];
