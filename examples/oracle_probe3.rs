use maght::fixtures::{oracle, random_transform};
use maght::recording::Recording;
use maght::{Localizer, Params};
use nalgebra::UnitQuaternion;
use std::path::Path;

fn main() {
    let lambda: f64 = std::env::var("LAMBDA").map(|v| v.parse().unwrap()).unwrap_or(0.5);
    for seed in 0..8u64 {
        let truth = random_transform(seed, 50.0);
        let sc = oracle(seed, truth);
        let params = Params { lambda, ..Params::default() };
        let rec = Recording::new(&sc.odometry, &sc.mag, &UnitQuaternion::identity(), params.lambda, Path::new("mag")).unwrap();
        let loc = Localizer::new(&sc.map, &params).unwrap();
        let windows: Vec<_> = rec.windows(&params).iter().map(|w| loc.prepare(w)).collect();
        let res = loc.locate_batch(&windows);
        let mut et = vec![]; let mut ey = vec![]; let mut correct = 0;
        for (w, r) in windows.iter().zip(&res) {
            if let Some(p) = r.pose {
                let c = w.origin;
                let e = (p.apply(c) - truth.apply(c)).norm();
                let y = maght::transform::angle_diff(p.yaw, truth.yaw).to_degrees().abs();
                if e < 1.0 && y < 12.0 { correct += 1; et.push(e); ey.push(y); }
            }
        }
        et.sort_by(f64::total_cmp); ey.sort_by(f64::total_cmp);
        println!("seed {seed} nodes {} correct {correct}/{} median et {:.3} ey {:.2} p90 et {:.3} ey {:.2}", sc.map.len(), res.len(), et[et.len()/2], ey[ey.len()/2], et[et.len()*9/10], ey[ey.len()*9/10]);
    }
}
