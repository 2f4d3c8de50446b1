//! The pair kernel's four-lane batch path must give the bits of its scalar path: each
//! lane does the scalar operations in the same order, and a lane that makes, breaks or
//! limits a contact is handed to the scalar code. Checked on a kicked cake, where all
//! of these happen, for several effect sets (each its own monomorphised kernel).

use dustcal::effects::{Damping, Effects, Glue, Spring};
use dustcal::engine::{DEFAULT_DT_FRACTION, Simulation};
use dustcal::generate::GeneratorSpec;
use dustcal::material::Material;
use dustcal::walls::Wall;
use nalgebra::Vector3;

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
    dustcal::kernel::force_scalar_pairs(scalar);
    let m = Material::silicate();
    let spec: GeneratorSpec = toml::from_str(
        "method = \"bam\"\nmigration = \"center\"\nparticles = 1200\nm1 = 1.0\nm2 = 0.85\n",
    )
    .unwrap();
    let sample = spec.build(&m, 5, None).unwrap().sorted_spatially(m.radius);
    let mut sim = Simulation::new(
        m.clone(),
        fx,
        DEFAULT_DT_FRACTION * m.sliding_period,
        &sample,
    )
    .unwrap();
    if fx.glue.is_some() {
        // A glued plate just below the lowest grain: pairs within 8 r of it have κ > 1.
        let low = sim.pos.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
        let mut plate = Wall::new(
            "bottom",
            Vector3::new(0.0, low - m.radius, 0.0),
            Vector3::y(),
        )
        .unwrap();
        plate.glue = true;
        sim.set_walls(vec![plate]).unwrap();
    }
    // A fixed, irregular kick from the grain index: contacts roll, slide, twist past
    // their limits, break and form.
    let v: Vec<Vector3<f64>> = (0..sim.len())
        .map(|k| {
            let s = (k as f64 * 0.618_033_988_75).fract() - 0.5;
            let t = (k as f64 * 0.414_213_562_37).fract() - 0.5;
            Vector3::new(s, t, s * t) * 300.0 // cm/s
        })
        .collect();
    sim.set_velocities(v);
    let (mut made, mut broken, mut batched, mut active) = (0, 0, 0, 0);
    for _ in 0..250 {
        sim.step().unwrap();
        made += sim.last_tally.made;
        broken += sim.last_tally.broken;
        batched += sim.last_tally.batched;
        active += sim.last_tally.active;
    }
    dustcal::kernel::force_scalar_pairs(false);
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
