//! A scene shaped like the paper's robot demo, for the agent's tests.

use psg4d_core::{Entity, Mask, MaskTube, Modality, Relation, Rle, SceneGraph4D, Span, Vocabulary};

/// 120 frames at 2 fps (60 s): a person holds and drinks from a bottle,
/// drops it on the floor and walks away.
pub fn demo_graph() -> SceneGraph4D {
    let vocab = Vocabulary::from_strs(
        &["person", "bottle"],
        &["floor"],
        &[
            "holding",
            "drinking from",
            "dropping",
            "on",
            "walking away from",
        ],
    );
    let mut g = SceneGraph4D::new("demo", 120, 4, 4, Modality::Rgbd, vocab);
    g.fps = Some(2.0);
    let tube = |frames: std::ops::Range<u32>| {
        let mut t = MaskTube::new();
        for f in frames {
            t.push(f, Mask::Pixels(Rle::from_intervals(4, 4, &[(0, 2)])))
                .unwrap();
        }
        t
    };
    let mut person = Entity::new(1, "person", tube(0..120));
    person.centroids = Some(vec![Some([-1.0, 0.0, 3.0]); 120]);
    let mut bottle = Entity::new(2, "bottle", tube(0..120));
    bottle.centroids = Some(
        (0..120)
            .map(|f| Some([0.5, 0.2, if f < 50 { 3.0 } else { 2.4 }]))
            .collect(),
    );
    let floor = Entity::new(3, "floor", tube(0..120));
    g.entities = vec![person, bottle, floor];
    let rel = |s: u32, p: &str, o: u32, spans: &[(u32, u32)]| {
        Relation::new(
            s,
            o,
            p,
            spans.iter().map(|&(a, b)| Span::new(a, b)).collect(),
        )
    };
    g.relations = vec![
        rel(1, "holding", 2, &[(0, 47)]),
        rel(1, "drinking from", 2, &[(10, 30)]),
        rel(1, "dropping", 2, &[(48, 52)]),
        rel(2, "on", 3, &[(53, 119)]),
        rel(1, "walking away from", 2, &[(60, 119)]),
    ];
    g
}
