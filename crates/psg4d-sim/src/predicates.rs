//! The predicates the simulator names: one constant per predicate, shared
//! by the presets' vocabularies (`gta::PREDICATES`, `hoi::PREDICATES`) and
//! the rules that fire them (`relations`), so a name is spelled once.

pub const WALKING_ON: &str = "walking on";
pub const STANDING_ON: &str = "standing on";
pub const SITTING_ON: &str = "sitting on";
pub const LYING_ON: &str = "lying on";
pub const RIDING: &str = "riding";
pub const GETTING_ON: &str = "getting on";
pub const GETTING_OFF: &str = "getting off";
pub const FALLING_OFF: &str = "falling off";
pub const TALKING_TO: &str = "talking to";
pub const LOOKING_AT: &str = "looking at";
pub const WALKING_TOWARD: &str = "walking toward";
pub const WALKING_AWAY_FROM: &str = "walking away from";
pub const FOLLOWING: &str = "following";
pub const HOLDING: &str = "holding";
pub const CARRYING: &str = "carrying";
pub const DRINKING_FROM: &str = "drinking from";
pub const DROPPING: &str = "dropping";
pub const THROWING: &str = "throwing";
pub const PICKING_UP: &str = "picking up";
pub const PUTTING_DOWN: &str = "putting down";
pub const PUSHING: &str = "pushing";
pub const DRIVING: &str = "driving";
pub const ON: &str = "on";
pub const NEXT_TO: &str = "next to";
pub const IN_FRONT_OF: &str = "in front of";
pub const BEHIND: &str = "behind";
pub const REACHING_FOR: &str = "reaching for";
pub const POURING_INTO: &str = "pouring into";
pub const OPENING: &str = "opening";
pub const CLOSING: &str = "closing";
pub const PULLING: &str = "pulling";
pub const TOUCHING: &str = "touching";
pub const IN: &str = "in";
