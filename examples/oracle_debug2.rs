use maght::cluster::dbscan;
use maght::fixtures::{oracle, random_transform};
use maght::recording::Recording;
use maght::transform::{GravityTransform, angle_diff};
use maght::{Localizer, Params};
use nalgebra::UnitQuaternion;
use std::path::Path;

fn main() {
    let seed: u64 = std::env::var("SEED").map(|v| v.parse().unwrap()).unwrap_or(1);
    let length: f64 = std::env::var("LEN").map(|v| v.parse().unwrap()).unwrap_or(12.0);
    let truth = random_transform(seed, 50.0);
    let sc = oracle(seed, truth);
    let params = Params { length, ..Params::default() };
    let rec = Recording::new(&sc.odometry, &sc.mag, &UnitQuaternion::identity(), params.lambda, Path::new("mag")).unwrap();
    let loc = Localizer::new(&sc.map, &params).unwrap();
    for k in [0usize, 12] {
        let w = rec.window(k, &params);
        let pw = loc.prepare(&w);
        let t_local = GravityTransform::from_translation(-loc.origin()).compose(&truth).compose(&GravityTransform::from_translation(w.origin));
        // offsets per sample: for each sample, matched votes errors
        let mut votes_per_sample = vec![];
        let mut all = vec![];
        for s in &pw.samples {
            let mut m = vec![];
            loc.index().matches(s, loc.nodes(), &mut m);
            let vs: Vec<_> = m.iter().map(|&j| maght::vote::cast_vote(s, &loc.nodes()[j as usize])).collect();
            let near: Vec<_> = vs.iter().filter(|v| {
                let e = nalgebra::Vector3::new(v.x as f64 - t_local.x, v.y as f64 - t_local.y, v.z as f64 - t_local.z);
                e.norm() < 0.6 && angle_diff((v.s as f64).atan2(v.c as f64), t_local.yaw).abs() < 0.1
            }).copied().collect();
            votes_per_sample.push((vs.len(), near.len()));
            all.extend(near);
        }
        let n = all.len() as f64;
        let mean = |f: &dyn Fn(&maght::layout::Vote) -> f64| all.iter().map(f).sum::<f64>() / n;
        println!("window {k}: per-sample (matches, near truth) {:?}", votes_per_sample);
        println!("  near-truth votes {} mean error ({:.3},{:.3},{:.3}) yaw {:.2} deg", all.len(), mean(&|v| v.x as f64) - t_local.x, mean(&|v| v.y as f64) - t_local.y, mean(&|v| v.z as f64) - t_local.z,
           angle_diff(mean(&|v| v.s as f64).atan2(mean(&|v| v.c as f64)), t_local.yaw).to_degrees());
        let votes = loc.votes(&pw);
        let cl = dbscan(&votes, &loc.dbscan_params());
        let est = maght::estimate::estimate(&votes, &cl).unwrap();
        let e = est.transform;
        println!("  cluster size {} err ({:.3},{:.3},{:.3}) yaw {:.2}", est.size, e.x - t_local.x, e.y - t_local.y, e.z - t_local.z, angle_diff(e.yaw, t_local.yaw).to_degrees());
    }
}
