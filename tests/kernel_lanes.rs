//! The pair kernel's four-lane batch path must give the bits of its scalar path: each
//! lane does the scalar operations in the same order, and a lane that makes, breaks or
//! limits a contact is handed to the scalar code. Checked on a kicked cake, where all
//! of these happen, for several effect sets (each its own monomorphised kernel). The
//! scalar runs also go without the kernel's prefetch of grain j ([`dustcal::engine::prefetch`]),
//! so the comparison covers that hint too.

mod common;

use dustcal::engine::effects::{Damping, Effects, Glue, Spring};
use dustcal::engine::kernel::KernelOptions;

/// Bits of positions, velocities and angular velocities after the run, and the pairs
/// made, broken and finished on the lane path over it.
struct Outcome {
    bits: Vec<u64>,
    made: u64,
    broken: u64,
    batched: u64,
    active: u64,
}

fn run(fx: Effects, scalar: bool) -> Outcome {
    let mut sim = common::bam_simulation(1200, 5, fx);
    sim.kernel = KernelOptions {
        lanes: !scalar,
        prefetch: !scalar,
        ..KernelOptions::default()
    };
    if fx.glue.is_some() {
        common::glue_plate_below(&mut sim);
    }
    // Contacts roll, slide, twist past their limits, break and form.
    sim.set_velocities(common::index_kick(sim.len(), 300.0));
    let (mut made, mut broken, mut batched, mut active) = (0, 0, 0, 0);
    for _ in 0..250 {
        sim.step().unwrap();
        made += sim.last_tally.made;
        broken += sim.last_tally.broken;
        batched += sim.last_tally.batched;
        active += sim.last_tally.active;
    }
    let bits = [&sim.pos, &sim.vel, &sim.omega]
        .iter()
        .flat_map(|v| v.iter().flat_map(|x| x.iter().map(|c| c.to_bits())))
        .collect();
    Outcome {
        bits,
        made,
        broken,
        batched,
        active,
    }
}

#[test]
fn lane_and_scalar_pair_paths_give_the_same_bits() {
    let sets = [
        ("all effects", Effects::default()),
        (
            "elastic springs, no damping",
            Effects {
                rolling: Spring::Elastic,
                sliding: Spring::Elastic,
                twisting: Spring::Elastic,
                damping: Damping::None,
                ..Effects::default()
            },
        ),
        (
            "no rolling or twisting, constant damping",
            Effects {
                rolling: Spring::Off,
                twisting: Spring::Off,
                damping: Damping::Constant,
                ..Effects::default()
            },
        ),
        (
            "all effects, glued plate",
            Effects {
                glue: Some(Glue::default()),
                ..Effects::default()
            },
        ),
        (
            "normal force only",
            Effects {
                rolling: Spring::Off,
                sliding: Spring::Off,
                twisting: Spring::Off,
                ..Effects::default()
            },
        ),
    ];
    for (name, fx) in sets {
        let scalar = run(fx, true);
        let lanes = run(fx, false);
        assert_eq!(scalar.batched, 0, "{name}: the scalar run batched pairs");
        // The comparison covers both paths: most contacts on the lanes, and contacts
        // made and broken (always scalar) during the run.
        assert!(
            lanes.batched * 2 > lanes.active,
            "{name}: only {} of {} contact updates on the lane path",
            lanes.batched,
            lanes.active
        );
        assert!(
            lanes.made > 100 && lanes.broken > 100,
            "{name}: {} made, {} broken",
            lanes.made,
            lanes.broken
        );
        let first = scalar
            .bits
            .iter()
            .zip(&lanes.bits)
            .position(|(a, b)| a != b);
        assert_eq!(
            first, None,
            "{name}: the paths differ (first differing value)"
        );
        assert_eq!(scalar.bits.len(), lanes.bits.len());
        assert_eq!((scalar.made, scalar.broken), (lanes.made, lanes.broken));
    }
}
