//! `maght align`: the transform between two magnetic maps, or the global
//! arrangement of all the maps in a folder.

use super::common::{ParamArgs, Ui, open_backend, set_jobs};
use anyhow::{Context, Result};
use clap::Args;
use maght::align::arrange::{Arrangement, Edge, LoopCheck, arrange};
use maght::align::merge::{MergeStats, merge};
use maght::align::{AlignOptions, Alignment, PreparedMap, probes, solve};
use maght::io::{map_csv, tum};
use maght::trajectory::StampedPose;
use maght::{Backend, GravityTransform, Params};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `maght align`.
#[derive(Args, Debug)]
pub struct AlignArgs {
    /// Map A, the reference: the transform maps B's frame into A's. Both
    /// maps are lattices of step --lambda.
    #[arg(
        long,
        required_unless_present = "maps",
        conflicts_with = "maps",
        requires = "map_b"
    )]
    pub map: Option<PathBuf>,
    /// Map B, cut into probes that are localized in A.
    #[arg(long, requires = "map")]
    pub map_b: Option<PathBuf>,
    /// All-pairs mode: align every pair of the map CSVs (`*.csv`) in this
    /// folder and arrange them in one frame.
    #[arg(long)]
    pub maps: Option<PathBuf>,
    /// All-pairs mode: the map (file name, with or without `.csv`) whose
    /// frame the arrangement is in [default: the first by name].
    #[arg(long, requires = "maps")]
    pub reference: Option<String>,
    /// The result, as JSON.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the transform as a TUM pose (B's origin in A, timestamp 0;
    /// an empty file without an overlap); in all-pairs mode one pose per
    /// connected map, timestamped by its index.
    #[arg(long)]
    pub tum_out: Option<PathBuf>,
    /// Also write the maps merged in A's (the reference's) frame, on A's
    /// nodes plus the nodes of B beyond A (not written without an overlap).
    #[arg(long)]
    pub merged_out: Option<PathBuf>,
    /// Which implementation localizes the probes.
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    pub backend: Backend,
    /// Worker threads for the CPU path (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    #[command(flatten)]
    pub search: SearchArgs,
    #[command(flatten)]
    pub params: ParamArgs,
}

/// The alignment search's own flags.
#[derive(Args, Debug, Clone)]
#[command(next_help_heading = "Alignment search")]
pub struct SearchArgs {
    /// Probe walks cut from map B.
    #[arg(long, default_value_t = AlignOptions::default().probes)]
    pub probes: usize,
    /// Length of each probe walk (m) [default: = --length].
    #[arg(long)]
    pub probe_length: Option<f64>,
    /// Seed of the probe generator.
    #[arg(long, default_value_t = AlignOptions::default().seed)]
    pub seed: u64,
    /// Radius (m, yaw scaled by r) within which probe estimates agree.
    #[arg(long, default_value_t = AlignOptions::default().consensus_eps)]
    pub consensus_eps: f64,
    /// Fewest agreeing probes inside A for an overlap.
    #[arg(long, default_value_t = AlignOptions::default().min_agreeing)]
    pub min_agreeing: usize,
    /// Agreeing probes must outnumber a competing consensus by this factor.
    #[arg(long, default_value_t = AlignOptions::default().ratio)]
    pub ratio: f64,
    /// Fewest agreeing probes per probe that the transform puts inside A.
    #[arg(long, default_value_t = AlignOptions::default().min_agreeing_fraction)]
    pub min_agreeing_fraction: f64,
    /// Largest accepted median field residual over the field spread.
    #[arg(long, default_value_t = AlignOptions::default().max_residual_ratio)]
    pub max_residual_ratio: f64,
    /// A node of B inside A is an overlap node below this residual (µT).
    #[arg(long, default_value_t = AlignOptions::default().inlier_residual)]
    pub inlier_residual: f64,
    /// Fewest overlap nodes for an overlap.
    #[arg(long, default_value_t = AlignOptions::default().min_overlap_nodes)]
    pub min_overlap_nodes: usize,
    /// Most nodes entering the refinement.
    #[arg(long, default_value_t = AlignOptions::default().max_refine_points)]
    pub max_refine_points: usize,
}

impl SearchArgs {
    /// The validated options.
    pub fn options(&self) -> Result<AlignOptions> {
        let o = AlignOptions {
            probes: self.probes,
            probe_length: self.probe_length,
            seed: self.seed,
            consensus_eps: self.consensus_eps,
            min_agreeing: self.min_agreeing,
            ratio: self.ratio,
            min_agreeing_fraction: self.min_agreeing_fraction,
            max_residual_ratio: self.max_residual_ratio,
            inlier_residual: self.inlier_residual,
            min_overlap_nodes: self.min_overlap_nodes,
            max_refine_points: self.max_refine_points,
        };
        o.validate()?;
        Ok(o)
    }
}

/// `ALIGN.json` of the two-map mode.
#[derive(Serialize)]
struct PairJson<'a> {
    #[serde(flatten)]
    alignment: &'a Alignment,
    map_a: String,
    map_b: String,
    nodes_a: usize,
    nodes_b: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    merged: Option<MergedJson>,
    backend: String,
    localize_s: f64,
    time_s: f64,
}

/// What `--merged-out` wrote.
#[derive(Serialize)]
struct MergedJson {
    file: String,
    nodes: usize,
    /// Maps merged (all-pairs mode: the connected ones).
    maps: usize,
    /// How the nodes came about (two-map mode).
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    stats: Option<MergeStats>,
}

/// One map of the all-pairs mode.
#[derive(Serialize)]
struct MapJson {
    index: usize,
    name: String,
    file: String,
    nodes: usize,
    connected: bool,
    component: usize,
    x: Option<f64>,
    y: Option<f64>,
    z: Option<f64>,
    yaw: Option<f64>,
}

/// One pair of the all-pairs mode.
#[derive(Serialize)]
struct PairEntry<'a> {
    a: &'a str,
    b: &'a str,
    #[serde(flatten)]
    alignment: &'a Alignment,
}

/// A tree edge of the all-pairs mode.
#[derive(Serialize)]
struct TreeJson<'a> {
    a: &'a str,
    b: &'a str,
    confidence: f64,
}

/// A loop check of the all-pairs mode, with map names.
#[derive(Serialize)]
struct LoopJson<'a> {
    a: &'a str,
    b: &'a str,
    translation_error: f64,
    yaw_error: f64,
}

/// `ALIGN.json` of the all-pairs mode.
#[derive(Serialize)]
struct AllPairsJson<'a> {
    reference: &'a str,
    maps: Vec<MapJson>,
    pairs: Vec<PairEntry<'a>>,
    tree: Vec<TreeJson<'a>>,
    loops: Vec<LoopJson<'a>>,
    disconnected: Vec<&'a str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    merged: Option<MergedJson>,
    backend: String,
    localize_s: f64,
    time_s: f64,
}

/// Runs `maght align`.
pub fn run(args: AlignArgs, ui: &Ui) -> Result<()> {
    set_jobs(args.jobs)?;
    // Bad flags fail before any file is read.
    args.params.params()?;
    let options = args.search.options()?;
    match (&args.maps, &args.map, &args.map_b) {
        (Some(dir), _, _) => run_all_pairs(&args, dir, &options, ui),
        (None, Some(a), Some(b)) => run_pair(&args, a, b, &options, ui),
        // clap enforces --map with --map-b, or --maps.
        _ => anyhow::bail!("give --map and --map-b, or --maps"),
    }
}

/// The maps at `paths` and the parameters to align them with: λ is the
/// first map's lattice step (or `--lambda`), and every map must share it.
fn read_maps(args: &AlignArgs, paths: &[PathBuf], ui: &Ui) -> Result<(Vec<PreparedMap>, Params)> {
    let maps: Vec<maght::MagneticMap> = paths
        .iter()
        .map(|p| map_csv::read_map(p))
        .collect::<maght::Result<_>>()?;
    let params = args.params.params_for_map(&maps[0], ui)?;
    let prepared = maps
        .into_iter()
        .zip(paths)
        .map(|(map, path)| {
            // Each map's own step (an explicit --lambda it contradicts is
            // an error there), which must be the first map's.
            let (step, _) =
                maght::map::lattice::resolve_step(&map, args.params.lambda, params.lambda)
                    .with_context(|| path.display().to_string())?;
            if !maght::map::lattice::same_step(step, params.lambda) {
                return Err(maght::Error::input(
                    path,
                    format!(
                        "its lattice step is {step} m, the first map's ({}) {} m: align \
                         needs maps of one lattice step",
                        paths[0].display(),
                        params.lambda
                    ),
                )
                .into());
            }
            PreparedMap::new(map, params.lambda).with_context(|| path.display().to_string())
        })
        .collect::<Result<_>>()?;
    Ok((prepared, params))
}

/// Checks the outputs against the maps read (and each other) before any work.
fn check_outputs(args: &AlignArgs, maps: &[(&str, &Path)]) -> Result<()> {
    let mut inputs: Vec<(&str, Option<&Path>)> = maps.iter().map(|(f, p)| (*f, Some(*p))).collect();
    inputs.push(("confidence-model", args.params.confidence_model.as_deref()));
    super::outputs::check(
        &inputs,
        &[
            ("out", Some(&args.out)),
            ("tum-out", args.tum_out.as_deref()),
            ("merged-out", args.merged_out.as_deref()),
        ],
    )
}

fn pose_line(t: &GravityTransform, stamp: f64) -> StampedPose {
    StampedPose {
        t: stamp,
        position: t.translation(),
        rotation: t.rotation(),
    }
}

fn run_pair(
    args: &AlignArgs,
    path_a: &Path,
    path_b: &Path,
    options: &AlignOptions,
    ui: &Ui,
) -> Result<()> {
    let start = Instant::now();
    check_outputs(args, &[("map", path_a), ("map-b", path_b)])?;
    let (maps, params) = read_maps(args, &[path_a.to_path_buf(), path_b.to_path_buf()], ui)?;
    let params = &params;
    let [a, b]: [PreparedMap; 2] = maps
        .try_into()
        .map_err(|_| anyhow::anyhow!("two maps were read"))?;
    let localizer = a.localizer(params)?;
    let backend = open_backend(args.backend, &localizer, ui)?;
    let windows = probes(&localizer, &b, options);
    ui.info(format!(
        "map A: {} nodes; map B: {} nodes; {} probes of {:.1} m{}",
        a.map.len(),
        b.map.len(),
        windows.len(),
        maght::align::probe_length(&b, params, options),
        if options.probe_length.is_none() {
            " (the window length, capped at 4/3 of map B's smaller extent; --probe-length to choose)"
        } else {
            ""
        }
    ));
    let t_locate = Instant::now();
    let candidates = backend.localizer.candidates(&windows)?;
    let localize_s = t_locate.elapsed().as_secs_f64();
    let alignment = solve(&a, &b, &windows, &candidates, params, options);
    let mut staged = super::outputs::Staged::new();
    let merged = match (&args.merged_out, alignment.a_from_b()) {
        (Some(path), Some(t)) => {
            let (map, stats) = merge(&a, &b, &t);
            super::outputs::text(&mut staged, path, |w| map_csv::write_map_to(w, &map))?;
            Some(MergedJson {
                file: path.display().to_string(),
                nodes: map.len(),
                maps: 2,
                stats: Some(stats),
            })
        }
        (Some(path), None) => {
            ui.info(format!("no overlap: {} not written", path.display()));
            None
        }
        _ => None,
    };
    if let Some(path) = &args.tum_out {
        let poses: Vec<StampedPose> = alignment
            .a_from_b()
            .iter()
            .map(|t| pose_line(t, 0.0))
            .collect();
        super::outputs::text(&mut staged, path, |w| tum::write_tum_to(w, &poses))?;
    }
    let json = PairJson {
        alignment: &alignment,
        map_a: path_a.display().to_string(),
        map_b: path_b.display().to_string(),
        nodes_a: a.map.len(),
        nodes_b: b.map.len(),
        merged,
        backend: backend.localizer.describe(),
        localize_s,
        time_s: start.elapsed().as_secs_f64(),
    };
    super::outputs::json(&mut staged, &args.out, &json)?;
    staged.commit()?;
    match alignment.a_from_b() {
        Some(t) => ui.info(format!(
            "overlap: a_from_b = ({:.3}, {:.3}, {:.3}, {:.2}°), confidence {:.2}, {} of {} probes agree; \
             localization {:.3} s, total {:.3} s; wrote {}",
            t.x,
            t.y,
            t.z,
            t.yaw.to_degrees(),
            alignment.confidence,
            alignment.probes.agreeing,
            alignment.probes.probes,
            localize_s,
            start.elapsed().as_secs_f64(),
            args.out.display()
        )),
        None => ui.info(format!(
            "no overlap ({}); wrote {}",
            alignment.rejection.map(|r| r.to_string()).unwrap_or_default(),
            args.out.display()
        )),
    }
    Ok(())
}

/// The map CSVs of `dir`, sorted by file name.
fn map_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| maght::Error::io(dir, e))?;
    let mut files = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| maght::Error::io(dir, e))?.path();
        let is_csv = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
        if is_csv && path.is_file() {
            files.push(path);
        }
    }
    files.sort();
    if files.len() < 2 {
        return Err(maght::Error::input(
            dir,
            format!(
                "all-pairs alignment needs at least two map CSVs (*.csv), found {}",
                files.len()
            ),
        )
        .into());
    }
    Ok(files)
}

fn run_all_pairs(args: &AlignArgs, dir: &Path, options: &AlignOptions, ui: &Ui) -> Result<()> {
    let start = Instant::now();
    let files = map_files(dir)?;
    let names: Vec<String> = files
        .iter()
        .map(|f| {
            f.file_name().map_or_else(
                || f.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            )
        })
        .collect();
    let reference = match &args.reference {
        None => 0,
        Some(r) => names
            .iter()
            .position(|n| n == r || n.strip_suffix(".csv").is_some_and(|s| s == r))
            .ok_or_else(|| {
                maght::Error::param(
                    "reference",
                    format!(
                        "{r}: no such map in {} ({})",
                        dir.display(),
                        names.join(", ")
                    ),
                )
            })?,
    };
    let inputs: Vec<(&str, &Path)> = files.iter().map(|f| ("maps", f.as_path())).collect();
    check_outputs(args, &inputs)?;
    let (maps, params) = read_maps(args, &files, ui)?;
    let params = &params;
    let n = maps.len();
    ui.info(format!(
        "{n} maps in {}: {}",
        dir.display(),
        names.join(", ")
    ));

    // Probes of every map once; only the parameters matter for preparing
    // them, so the first map's localizer prepares them all.
    let first = maps[0].localizer(params)?;
    let map_probes: Vec<_> = maps.iter().map(|m| probes(&first, m, options)).collect();
    drop(first);

    let mut pairs: Vec<(usize, usize, Alignment)> = Vec::new();
    let mut localize_s = 0.0;
    let mut described = String::new();
    for i in 0..n - 1 {
        let localizer = maps[i].localizer(params)?;
        let backend = open_backend(args.backend, &localizer, ui)?;
        described = backend.localizer.describe();
        // All of the later maps' probes against map i in one batch.
        let batch: Vec<_> = map_probes[i + 1..].iter().flatten().cloned().collect();
        let t_locate = Instant::now();
        let candidates = backend.localizer.candidates(&batch)?;
        localize_s += t_locate.elapsed().as_secs_f64();
        let mut offset = 0;
        for j in i + 1..n {
            let k = map_probes[j].len();
            let alignment = solve(
                &maps[i],
                &maps[j],
                &map_probes[j],
                &candidates[offset..offset + k],
                params,
                options,
            );
            offset += k;
            ui.info(format!(
                "{} ← {}: {}",
                names[i],
                names[j],
                match alignment.a_from_b() {
                    Some(_) => format!(
                        "overlap, confidence {:.2}, {} of {} probes agree",
                        alignment.confidence, alignment.probes.agreeing, alignment.probes.probes
                    ),
                    None => format!(
                        "no overlap ({})",
                        alignment
                            .rejection
                            .map(|r| r.to_string())
                            .unwrap_or_default()
                    ),
                }
            ));
            pairs.push((i, j, alignment));
        }
    }
    let edges: Vec<Edge> = pairs
        .iter()
        .filter_map(|(i, j, al)| {
            al.a_from_b().map(|t| Edge {
                a: *i,
                b: *j,
                a_from_b: t,
                confidence: al.confidence,
                pivot_b: maps[*j].centroid(),
            })
        })
        .collect();
    let arrangement: Arrangement = arrange(n, &edges, reference)?;

    let mut staged = super::outputs::Staged::new();
    let merged = match &args.merged_out {
        Some(path) => {
            let (map, merged) = merge_all(&maps, &arrangement, params)?;
            super::outputs::text(&mut staged, path, |w| map_csv::write_map_to(w, &map))?;
            Some(MergedJson {
                file: path.display().to_string(),
                nodes: map.len(),
                maps: merged,
                stats: None,
            })
        }
        None => None,
    };
    if let Some(path) = &args.tum_out {
        let poses: Vec<StampedPose> = arrangement
            .poses
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.map(|t| pose_line(&t, i as f64)))
            .collect();
        super::outputs::text(&mut staged, path, |w| tum::write_tum_to(w, &poses))?;
    }
    let loop_json = |l: &LoopCheck| LoopJson {
        a: &names[l.a],
        b: &names[l.b],
        translation_error: l.translation_error,
        yaw_error: l.yaw_error,
    };
    let json = AllPairsJson {
        reference: &names[reference],
        maps: (0..n)
            .map(|i| {
                let pose = arrangement.poses[i];
                MapJson {
                    index: i,
                    name: names[i].clone(),
                    file: files[i].display().to_string(),
                    nodes: maps[i].map.len(),
                    connected: pose.is_some(),
                    component: arrangement.component[i],
                    x: pose.map(|t| t.x),
                    y: pose.map(|t| t.y),
                    z: pose.map(|t| t.z),
                    yaw: pose.map(|t| t.yaw),
                }
            })
            .collect(),
        pairs: pairs
            .iter()
            .map(|(i, j, al)| PairEntry {
                a: &names[*i],
                b: &names[*j],
                alignment: al,
            })
            .collect(),
        tree: arrangement
            .tree
            .iter()
            .map(|&e| TreeJson {
                a: &names[edges[e].a],
                b: &names[edges[e].b],
                confidence: edges[e].confidence,
            })
            .collect(),
        loops: arrangement.loops.iter().map(loop_json).collect(),
        disconnected: arrangement
            .disconnected()
            .into_iter()
            .map(|i| names[i].as_str())
            .collect(),
        merged,
        backend: described,
        localize_s,
        time_s: start.elapsed().as_secs_f64(),
    };
    super::outputs::json(&mut staged, &args.out, &json)?;
    staged.commit()?;
    ui.info(format!(
        "{} of {n} maps arranged in the frame of {}; disconnected: {}; {:.3} s; wrote {}",
        n - json.disconnected.len(),
        names[reference],
        if json.disconnected.is_empty() {
            "none".to_string()
        } else {
            json.disconnected.join(", ")
        },
        start.elapsed().as_secs_f64(),
        args.out.display()
    ));
    Ok(())
}

/// Every connected map merged into the reference's frame, nearest to the
/// reference first, each into the union of the ones before it (so the
/// union grows outwards from the reference). Returns the map and the
/// number of maps in it.
fn merge_all(
    maps: &[PreparedMap],
    arrangement: &Arrangement,
    params: &Params,
) -> Result<(maght::MagneticMap, usize)> {
    let reference = arrangement.reference;
    let distance = |k: usize| {
        arrangement.poses[k]
            .map(|t| (t.apply(maps[k].centroid()) - maps[reference].centroid()).norm())
            .unwrap_or(f64::INFINITY)
    };
    let mut order: Vec<usize> = (0..maps.len())
        .filter(|&i| i != reference && arrangement.poses[i].is_some())
        .collect();
    order.sort_by(|&i, &j| distance(i).total_cmp(&distance(j)).then(i.cmp(&j)));
    let mut union = PreparedMap::new(maps[reference].map.clone(), params.lambda)?;
    for &k in &order {
        let Some(t) = arrangement.poses[k] else {
            continue;
        };
        let (map, _) = merge(&union, &maps[k], &t);
        union = PreparedMap::new(map, params.lambda)?;
    }
    Ok((union.map, order.len() + 1))
}
