//! `launch report RUN_DIR… --out DIR`: the Table I comparison of trained runs on held-out
//! episodes. Each run's chosen snapshot (`validation/best.json`, picked on validation houses
//! only) is evaluated greedily once per episode file (`actor eval --agent dqn`, resumable,
//! into `RUN_DIR/test-<stem>-<key>-u<updates>/`, `<key>` the first 8 digits of the file's
//! content fingerprint, or an older `test-<stem>-u<updates>/` whose `eval.json` records
//! that content; with `--limit` under `DIR/runs/` instead, never in the record); the
//! baselines (frontier, random, oracle by default) run on the same episodes into
//! `DIR/baselines/` (directories keyed the same way). Every row counts exactly the episodes
//! the table names (the first `--limit` of the file, else all); a run given twice (one
//! directory, or two records of one row and seed) and an episode file given twice are
//! refused, and every episode file is checked before any evaluation (module
//! [`report_dirs`](super::report_dirs)). Runs of one variant (seeds) are
//! pooled: the cell is the mean over their episodes, its 95 % interval a bootstrap over
//! seeds and, within each drawn seed, over episodes (over episodes alone for one seed).
//! The baselines run with the runs' camera and step limit (runs that differ in them are
//! refused). Runs with estimated semantics (`run.segmentation = "estimated"`) are rows of their own
//! ("SSCNav (estimated seg.)"), and the baselines then run with the same network too
//! (`DIR/baselines/<agent>-<episodes>-estimated/`) beside their ground-truth rows; a
//! completion-guided baseline (`frontier-completion`, `-confidence`, `-binary`) is then guided
//! by the estimated runs' completion weights (their `*_seg` networks), its ground-truth row by
//! the agent's default G+ weights.
//! Writes `DIR/table-<episodes>.md` per episode file (with each row's stop-checker false-stop
//! rate) and `DIR/curves.png` (every run's
//! validation SPL against updates).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use actor::eval::bootstrap::{self, Interval};
use actor::eval::results::{EpisodeResult, load_results};
use anyhow::Context;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sscnav_common::labels::TARGETS;
use sscnav_common::runfile::RunFile;
use sscnav_common::segmentation::Segmentation;
use sscnav_common::viz::plot::LinePlot;
use sscnav_common::viz::save_png;

use super::report_dirs::{EpisodeSet, check_distinct, shown};
use crate::child::binary;
use crate::rundir::{RunDir, absolute, write_atomic};
use crate::validation::{CurvePoint, curve};

/// Arguments of `launch report`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run directories (each with `config.toml` and `validation/best.json`).
    #[arg(required = true)]
    pub run_dirs: Vec<PathBuf>,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Held-out episode files, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "data/episodes/test.json,data/episodes/test-large.json"
    )]
    pub episodes: Vec<PathBuf>,
    /// Baseline agents beside the runs, comma-separated (none: empty).
    #[arg(long, value_delimiter = ',', default_value = "frontier,random,oracle")]
    pub baselines: Vec<String>,
    /// With runs of estimated semantics: the baselines also run with their segmentation
    /// network, comma-separated, each one of `--baselines` (default: all of them; none:
    /// empty). Each such row is as long to evaluate as a trained one.
    #[arg(long, value_delimiter = ',')]
    pub estimated_baselines: Option<Vec<String>>,
    /// Only the first N episodes of each file, in every row (a quick look; the table says
    /// so). The trained rows are then evaluated under `--out` (`DIR/runs/`), never into a
    /// run record's own directory.
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub limit: Option<usize>,
    /// Test-time ε of the trained rows (`actor eval --epsilon`: a uniformly random action
    /// with this probability, seeded per episode); 0, the default, is the greedy policy the
    /// paper evaluates. The snapshots are still the ones the (greedy) validation curves chose.
    #[arg(long, default_value_t = 0.0, value_parser = sscnav_common::values::unit_f64)]
    pub test_epsilon: f64,
    /// Parallel evaluation processes per `actor eval`.
    #[arg(long, default_value_t = 1, value_parser = sscnav_common::values::positive_usize)]
    pub jobs: usize,
    /// Directory of the actor binary (default: launch's own).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

/// One seed's results of a row: (training seed, episode results).
type SeedResults = (u64, Vec<EpisodeResult>);

/// One trained run as the report sees it.
struct RunInfo {
    dir: RunDir,
    config: PathBuf,
    variant: String,
    seed: u64,
    best: CurvePoint,
    /// The run's semantics (`estimated`: with its network, resolved).
    semantics: Segmentation,
    seg_weights: Option<PathBuf>,
    /// Its completion + confidence weights (resolved; the estimated-semantics baselines that
    /// are guided by a completion use those of the estimated runs).
    completion_weights: PathBuf,
    /// Camera width, height and step limit of its episodes (the baselines run with them).
    episode_settings: (usize, usize, u32),
}

/// A row's name: the variant, marked when its semantics are estimated (the paper's main rows;
/// G+ rows carry the plain name).
fn row_name(name: &str, semantics: Segmentation) -> String {
    match semantics {
        Segmentation::Gt => name.to_string(),
        Segmentation::Estimated => format!("{name} (estimated seg.)"),
    }
}

/// Whether baseline agent `name` is one of the completion-guided frontier explorers that
/// run a completion (and take `--completion`; `frontier-binary` runs none).
fn is_guided(name: &str) -> bool {
    matches!(name, "frontier-completion" | "frontier-confidence")
}

/// `-eps<E>` for a test-time ε above 0 (the directory of greedy results has none).
fn eps_suffix(epsilon: f64) -> String {
    if epsilon > 0.0 {
        format!("-eps{epsilon}")
    } else {
        String::new()
    }
}

fn run_info(path: &Path) -> anyhow::Result<RunInfo> {
    let dir = RunDir::new(path);
    let config = absolute(&dir.config())?;
    let rf = RunFile::load(&config).with_context(|| {
        format!(
            "{}: not a run directory (no readable config.toml)",
            path.display()
        )
    })?;
    let best_path = crate::validation::validation_dir(&dir).join("best.json");
    let text = std::fs::read_to_string(&best_path).with_context(|| {
        format!(
            "{}: no chosen snapshot (a run with [validation]; `launch validate` evaluates its snapshots)",
            best_path.display()
        )
    })?;
    let best: CurvePoint = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a validation point", best_path.display()))?;
    // Canonical paths: two records in different directories name one network by different
    // relative paths (`a/../../w` and `b/c/../../../w`), and the report compares them.
    let weights_file = |field: &str, w: &Path| -> anyhow::Result<PathBuf> {
        let p = rf.resolve(&config, w);
        std::fs::canonicalize(&p).with_context(|| {
            format!(
                "{}: {field} = {:?}: {} not found",
                config.display(),
                w.display(),
                p.display()
            )
        })
    };
    let seg_weights = match &rf.run.segmentation_weights {
        Some(w) => Some(weights_file("run.segmentation_weights", w)?),
        None => None,
    };
    let completion_weights = weights_file("completion.weights", &rf.completion.weights)?;
    Ok(RunInfo {
        dir,
        config,
        variant: rf.setting_name(),
        seed: rf.run.seed,
        best,
        semantics: rf.run.segmentation,
        seg_weights,
        completion_weights,
        episode_settings: (
            rf.actors.camera_width,
            rf.actors.camera_height,
            rf.actors.max_episode_steps,
        ),
    })
}

/// `actor eval` into `out` (resumable) and its results of exactly `set`'s episodes.
fn eval(
    args: &Args,
    agent_args: &[&str],
    set: &EpisodeSet,
    out: &Path,
) -> anyhow::Result<Vec<EpisodeResult>> {
    let episodes = &set.path;
    let actor = binary(args.bin_dir.as_deref(), "actor")?;
    let mut cmd = Command::new(&actor);
    cmd.arg("eval")
        .args(agent_args)
        .arg("--episodes")
        .arg(episodes)
        .arg("--out")
        .arg(out)
        .args([
            "--jobs",
            &args.jobs.to_string(),
            "--quiet",
            "--threads",
            "1",
        ])
        .env("RAYON_NUM_THREADS", "1")
        // The evaluation dies with the report (`actor eval` asks the kernel for a SIGKILL
        // when its parent ends), so a killed report leaves no writer behind.
        .env(
            sscnav_common::ipc::SUPERVISOR_PID_ENV,
            std::process::id().to_string(),
        )
        .stdout(Stdio::null());
    if let Some(n) = args.limit {
        cmd.args(["--limit", &n.to_string()]);
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("running {}", actor.display()))?;
    // A stopped report (SIGTERM / SIGINT) ends its evaluation too, instead of leaving it
    // running on its own beside the evaluation a resumed report would start.
    let stop = crate::signals::termination_requested;
    let Some(status) = crate::validation::wait_unless_stopped(&mut child, &stop)? else {
        anyhow::bail!(
            "stopped during {}; its results so far are kept: resume with the same command",
            out.display()
        );
    };
    anyhow::ensure!(status.success(), "{cmd:?} failed ({status})");
    let path = out.join("results.jsonl");
    let all = load_results(&path).with_context(|| format!("reading {}", path.display()))?;
    set.select(all, out)
}

/// 95 % intervals of the pooled mean over `groups` (seeds), resampling seeds and then
/// episodes within each drawn seed (episodes only for one group).
fn pooled_interval(groups: &[Vec<(f64, f64)>]) -> Option<(Interval, Interval)> {
    let groups: Vec<&Vec<(f64, f64)>> = groups.iter().filter(|g| !g.is_empty()).collect();
    match groups.len() {
        0 => None,
        1 => bootstrap::success_spl(groups[0]),
        k => {
            let mut rng = ChaCha8Rng::seed_from_u64(0x5EED_5EED ^ k as u64);
            let (mut s, mut p) = (Vec::new(), Vec::new());
            for _ in 0..bootstrap::RESAMPLES {
                let (mut a, mut b, mut n) = (0.0, 0.0, 0usize);
                for _ in 0..k {
                    let g = groups[rng.random_range(0..k)];
                    for _ in 0..g.len() {
                        let (x, y) = g[rng.random_range(0..g.len())];
                        a += x;
                        b += y;
                    }
                    n += g.len();
                }
                s.push(a / n as f64);
                p.push(b / n as f64);
            }
            Some((
                bootstrap::percentiles(&mut s),
                bootstrap::percentiles(&mut p),
            ))
        }
    }
}

/// One cell: mean success / SPL over the groups' episodes of `category` (all for `None`)
/// with its interval.
fn cell(groups: &[Vec<EpisodeResult>], category: Option<&str>) -> String {
    let pairs: Vec<Vec<(f64, f64)>> = groups
        .iter()
        .map(|g| {
            g.iter()
                .filter(|r| category.is_none_or(|c| r.category == c))
                .map(|r| (f64::from(u8::from(r.success)), f64::from(r.spl)))
                .collect()
        })
        .collect();
    let n: usize = pairs.iter().map(Vec::len).sum();
    if n == 0 {
        return "–".into();
    }
    let s = pairs.iter().flatten().map(|x| x.0).sum::<f64>() / n as f64;
    let p = pairs.iter().flatten().map(|x| x.1).sum::<f64>() / n as f64;
    match pooled_interval(&pairs) {
        Some((a, b)) => format!(
            "{s:.3}/{p:.3} [{:.3}, {:.3}]/[{:.3}, {:.3}]",
            a.lo, a.hi, b.lo, b.hi
        ),
        None => format!("{s:.3}/{p:.3}"),
    }
}

/// Run `launch report`.
pub fn run(args: Args) -> anyhow::Result<()> {
    crate::signals::install();
    anyhow::ensure!(
        (0.0..=1.0).contains(&args.test_epsilon),
        "--test-epsilon {} (expected 0..=1)",
        args.test_epsilon
    );
    let runs: Vec<RunInfo> = args
        .run_dirs
        .iter()
        .map(|p| run_info(p))
        .collect::<anyhow::Result<_>>()?;
    check_distinct(
        runs.iter()
            .map(|r| (r.dir.root(), row_name(&r.variant, r.semantics), r.seed)),
    )?;
    // Every episode file and the actor binary before any evaluation.
    let sets: Vec<EpisodeSet> = args
        .episodes
        .iter()
        .map(|e| EpisodeSet::load(e, args.limit))
        .collect::<anyhow::Result<_>>()?;
    for (i, a) in sets.iter().enumerate() {
        if let Some(b) = sets[..i].iter().find(|b| b.fingerprint == a.fingerprint) {
            anyhow::bail!(
                "--episodes: {} and {} are one episode file (the same content): each counts once",
                b.shown,
                a.shown
            );
        }
    }
    // `table-<stem>.md`, keyed by the content where two files share a stem.
    let table_names: Vec<String> = sets
        .iter()
        .map(|a| {
            if sets.iter().filter(|b| b.stem == a.stem).count() > 1 {
                format!("{}-{}", a.stem, &a.fingerprint[..8])
            } else {
                a.stem.clone()
            }
        })
        .collect();
    binary(args.bin_dir.as_deref(), "actor")?;
    // One segmentation network at most among the runs.
    let mut nets: Vec<&PathBuf> = runs.iter().filter_map(|r| r.seg_weights.as_ref()).collect();
    nets.sort();
    nets.dedup();
    anyhow::ensure!(
        nets.len() <= 1,
        "runs with estimated semantics use different segmentation networks ({}): report them separately",
        nets.iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    // The baselines see the runs' camera and step limit.
    let (width, height, max_steps) = runs[0].episode_settings;
    if let Some(other) = runs
        .iter()
        .find(|r| r.episode_settings != runs[0].episode_settings)
    {
        anyhow::bail!(
            "{} and {} differ in camera size or step limit ({:?} vs {:?}: width, height, max steps): report them separately",
            runs[0].dir.root().display(),
            other.dir.root().display(),
            runs[0].episode_settings,
            other.episode_settings
        );
    }
    let episode_args = [
        "--width".to_string(),
        width.to_string(),
        "--height".into(),
        height.to_string(),
        "--max-steps".into(),
        max_steps.to_string(),
    ];
    // The completion-guided baselines with estimated semantics use the estimated runs'
    // completion weights (the `*_seg` networks), one file among them.
    let mut seg_completions: Vec<&PathBuf> = runs
        .iter()
        .filter(|r| r.semantics == Segmentation::Estimated)
        .map(|r| &r.completion_weights)
        .collect();
    seg_completions.sort();
    seg_completions.dedup();
    anyhow::ensure!(
        seg_completions.len() <= 1,
        "runs with estimated semantics use different completion weights ({}): report them separately",
        seg_completions
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    // Ground-truth baselines always; with estimated runs, the baselines with their network too
    // (those of `--estimated-baselines`).
    let baselines: Vec<&String> = args.baselines.iter().filter(|b| !b.is_empty()).collect();
    let estimated: Vec<&String> = match &args.estimated_baselines {
        None => baselines.clone(),
        Some(list) => list.iter().filter(|b| !b.is_empty()).collect(),
    };
    if let Some(b) = estimated.iter().find(|b| !baselines.contains(b)) {
        anyhow::bail!(
            "--estimated-baselines: '{b}' is not one of --baselines ({})",
            args.baselines.join(",")
        );
    }
    let mut baseline_semantics = vec![Segmentation::Gt];
    if let Some(&w) = nets.first() {
        baseline_semantics.push(Segmentation::Estimated);
        tracing::info!("estimated-semantics baselines with {}", w.display());
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    for (set, table_name) in sets.iter().zip(&table_names) {
        // Rows: one per variant (its seeds pooled), then the baselines.
        let mut rows: BTreeMap<(usize, String), Vec<SeedResults>> = BTreeMap::new();
        let order = ["SSCNav", "SSCNav-CF", "SSCNav-F", "SSCNav/BC", "SSCNav/SA"];
        for r in &runs {
            // A limited report never writes into a run record: its trained rows live under
            // --out, one directory per run (its name and the hash of its canonical path).
            let parent = match args.limit {
                None => r.dir.root().to_path_buf(),
                Some(_) => {
                    let canonical = std::fs::canonicalize(r.dir.root())?;
                    let key = actor::eval::fingerprint(canonical.as_os_str().as_encoded_bytes());
                    let name = canonical
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_else(|| "run".into());
                    args.out.join("runs").join(format!("{name}-{}", &key[..8]))
                }
            };
            let out = set.eval_dir(
                &parent,
                "test",
                &format!("-u{}{}", r.best.updates, eps_suffix(args.test_epsilon)),
            );
            let config = r.config.display().to_string();
            let weights = crate::cli::export_run::snapshot_file(&r.dir, &r.best)
                .display()
                .to_string();
            let res = eval(
                &args,
                &[
                    "--agent",
                    "dqn",
                    "--run-file",
                    &config,
                    "--weights",
                    &weights,
                    &format!("--epsilon={}", args.test_epsilon),
                ],
                set,
                &out,
            )?;
            let rank = order
                .iter()
                .position(|v| *v == r.variant)
                .unwrap_or(order.len());
            let rank = 2 * rank + usize::from(r.semantics == Segmentation::Estimated);
            let mut name = row_name(&r.variant, r.semantics);
            if args.test_epsilon > 0.0 {
                name += &format!(" (test ε {})", args.test_epsilon);
            }
            rows.entry((rank, name)).or_default().push((r.seed, res));
        }
        for (i, b) in baselines.iter().enumerate() {
            for (j, &sem) in baseline_semantics.iter().enumerate() {
                if sem == Segmentation::Estimated && !estimated.contains(b) {
                    continue;
                }
                let (dir, seg_args) = match (sem, nets.first()) {
                    (Segmentation::Estimated, Some(w)) => {
                        let mut a = vec![
                            "--segmentation".to_string(),
                            "estimated".into(),
                            "--segmentation-weights".into(),
                            w.display().to_string(),
                        ];
                        if let (true, Some(c)) = (is_guided(b), seg_completions.first()) {
                            a.extend(["--completion".to_string(), c.display().to_string()]);
                        }
                        ("-estimated", a)
                    }
                    _ => ("", Vec::new()),
                };
                let out = set.eval_dir(&args.out.join("baselines"), b, dir);
                let mut agent_args = vec!["--agent", b.as_str()];
                agent_args.extend(seg_args.iter().chain(&episode_args).map(String::as_str));
                let res = eval(&args, &agent_args, set, &out)?;
                rows.insert((100 + 2 * i + j, row_name(b, sem)), vec![(0, res)]);
            }
        }
        let mut md = format!(
            "# Table I on {}{}\n\nSuccess rate / SPL with bootstrap 95 % intervals (runs of one variant pooled: seeds, then episodes resampled). {}Runs: {}.\n\n| Model | seeds |",
            set.shown,
            args.limit
                .map_or(String::new(), |n| format!(" (first {n} episodes only)")),
            if args.test_epsilon > 0.0 {
                format!(
                    "The trained rows act ε-greedily at test (ε = {}, seeded per episode); the baselines as always. ",
                    args.test_epsilon
                )
            } else {
                "The trained rows act greedily. ".to_string()
            },
            runs.iter()
                .map(|r| format!(
                    "{} ({}, seed {}, snapshot at {} updates: val SPL {:.3})",
                    shown(r.dir.root()),
                    r.variant,
                    r.seed,
                    r.best.updates,
                    r.best.spl
                ))
                .collect::<Vec<_>>()
                .join("; ")
        );
        for t in TARGETS {
            let n = t.name();
            md += &format!(" {}{} |", n[..1].to_uppercase(), &n[1..]);
        }
        md += " Avg |\n|---|---|";
        md += &"---|".repeat(TARGETS.len() + 1);
        md.push('\n');
        for ((rank, name), seeds) in &rows {
            let groups: Vec<Vec<EpisodeResult>> = seeds.iter().map(|(_, r)| r.clone()).collect();
            let seed_list = if *rank >= 100 {
                "–".to_string()
            } else {
                seeds
                    .iter()
                    .map(|(s, _)| s.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            md += &format!("| {name} | {seed_list} |");
            for t in TARGETS {
                md += &format!(" {} |", cell(&groups, Some(t.name())));
            }
            md += &format!(" {} |\n", cell(&groups, None));
        }
        md += "\nThe stop checker per row: episodes it ended, and its false stops (ended short of success).\n\n| Model | checker stops | false stops | false-stop rate |\n|---|---:|---:|---:|\n";
        for ((_, name), seeds) in &rows {
            let all: Vec<EpisodeResult> = seeds.iter().flat_map(|(_, r)| r.clone()).collect();
            let (stops, false_stops) = actor::eval::results::false_stops(&all);
            md += &format!(
                "| {name} | {stops} | {false_stops} | {:.3} |\n",
                false_stops as f64 / stops.max(1) as f64
            );
        }
        let path = args.out.join(format!(
            "table-{table_name}{}.md",
            eps_suffix(args.test_epsilon)
        ));
        write_atomic(&path, &md)?;
        println!("{md}");
        tracing::info!("wrote {}", path.display());
    }
    let mut plot = LinePlot::new("VALIDATION SPL OF EVERY RUN", "updates", "SPL");
    for r in &runs {
        let pts: Vec<(f64, f64)> = curve(&r.dir)
            .values()
            .map(|p| (p.updates as f64, p.spl))
            .collect();
        plot = plot.with_series(&format!("{} s{}", r.variant, r.seed), pts);
    }
    save_png(
        &plot.render(crate::plots::WIDTH, crate::plots::HEIGHT),
        &args.out.join("curves.png"),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A record whose run file names `seg` and `completion` by the given relative paths.
    fn record(root: &Path, dir: &str, seg: &str, completion: &str) -> PathBuf {
        let d = root.join(dir);
        std::fs::create_dir_all(d.join("validation")).unwrap();
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../docs/table1/est-cf-s1/config.toml"
        ))
        .unwrap()
        .replace("../../../weights/segmentation-default.safetensors", seg)
        .replace("../../../weights/completion-seg.safetensors", completion);
        std::fs::write(d.join("config.toml"), text).unwrap();
        std::fs::write(
            d.join("validation/best.json"),
            r#"{"updates":10000,"transitions":1,"episodes":100,"success":0.5,"spl":0.25,"snapshot":"learner/snapshots/q-00010000.safetensors"}"#,
        )
        .unwrap();
        d
    }

    #[test]
    fn records_in_different_directories_name_one_network_by_one_path() {
        let root = std::env::temp_dir().join(format!("report-paths-{}", std::process::id()));
        std::fs::create_dir_all(&root).unwrap();
        std::fs::write(root.join("seg.safetensors"), b"x").unwrap();
        std::fs::write(root.join("completion.safetensors"), b"x").unwrap();
        let a = record(
            &root,
            "a",
            "../seg.safetensors",
            "../completion.safetensors",
        );
        let b = record(
            &root,
            "b/c",
            "../../seg.safetensors",
            "../../completion.safetensors",
        );
        let (ra, rb) = (run_info(&a).unwrap(), run_info(&b).unwrap());
        assert_eq!(ra.seg_weights, rb.seg_weights);
        assert!(
            ra.seg_weights
                .as_ref()
                .unwrap()
                .ends_with("seg.safetensors")
        );
        assert_eq!(ra.completion_weights, rb.completion_weights);
        // A network that is not there is named with the run file and the field.
        let c = record(
            &root,
            "d",
            "../missing.safetensors",
            "../completion.safetensors",
        );
        let err = format!("{:#}", run_info(&c).err().unwrap());
        assert!(
            err.contains("run.segmentation_weights") && err.contains("missing.safetensors"),
            "{err}"
        );
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn the_pooled_interval_widens_with_disagreeing_seeds() {
        let same: Vec<Vec<(f64, f64)>> = (0..3)
            .map(|_| {
                (0..100)
                    .map(|i| (f64::from(i % 2), 0.3 * f64::from(i % 2)))
                    .collect()
            })
            .collect();
        let apart: Vec<Vec<(f64, f64)>> = (0..3)
            .map(|k| {
                (0..100)
                    .map(|i| {
                        let s = f64::from(u8::from((i + 30 * k) % 100 < 20 + 30 * k));
                        (s, 0.3 * s)
                    })
                    .collect()
            })
            .collect();
        let (a, _) = pooled_interval(&same).unwrap();
        let (b, _) = pooled_interval(&apart).unwrap();
        assert!(a.lo <= 0.5 && 0.5 <= a.hi, "{a:?}");
        assert!(b.hi - b.lo > a.hi - a.lo, "{a:?} vs {b:?}");
        assert_eq!(pooled_interval(&[]), None);
        // One seed: the episode bootstrap itself.
        assert_eq!(
            pooled_interval(&same[..1]),
            bootstrap::success_spl(&same[0])
        );
    }
}
