//! `roomsense eval`: the paper's Table 1 and friends on labelled frames.

use std::str::FromStr;

use anyhow::{Context, anyhow, bail};
use roomsense::dataset::Dataset;
use roomsense::eval::confusers::{Confusers, ConfusingLandmarks, ConfusingWords};
use roomsense::eval::protocol::Protocol;
use roomsense::eval::report::{JsonReport, render};
use roomsense::eval::window::TemporalWindow;
use roomsense::eval::{Classifier, DescriptorChoice, EvalData, EvalSpec, plots};
use roomsense::features::cmd::{CmdGain, CmdReading, CmdSpec};
use roomsense::features::codebook::KmeansOptions;
use roomsense::features::{DescriptorSpec, daemon_default};

use roomsense::features::dsift::DsiftOptions;
use roomsense::recognizer::filter::DecisionOptions;
use roomsense::recognizer::landmarks::Site;
use roomsense::recognizer::quality::QualitySpec;
use roomsense::recognizer::svm::SvmSpec;

use super::progress::Bars;
use crate::cli::EvalArgs;

pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let spec = spec_from_args(args)?;
    let bars = Bars::new(args.quiet);
    let out = if let Some(dir) = &args.site {
        let site = Site::load(dir)?;
        let queries = Dataset::load_all(&args.queries)?;
        roomsense::eval::site::run_on_site(&spec, &site, &queries, &bars)?
    } else if args.scores.is_empty() {
        roomsense::eval::run(&spec, &bars)?
    } else {
        roomsense::eval::run_from_scores(&spec, &args.scores)?
    };
    match &spec.confusers {
        Some(Confusers::Words(c)) => println!(
            "Experiment: the gallery's words with a cosine above {} to another floor's suppressed, not what the daemon does",
            c.threshold
        ),
        Some(Confusers::Landmarks(c)) => println!(
            "Experiment: the gallery's frames correlating above {} with another floor's left out, not what the daemon does",
            c.threshold
        ),
        None => {}
    }
    if let Some(w) = &spec.window {
        println!(
            "Experiment: each frame's descriptor averaged over the {} s before it ({}), not what the daemon does",
            w.seconds,
            if w.gallery {
                "queries and gallery"
            } else {
                "queries only"
            }
        );
    }
    print!("{}", render(&out));
    if let Some(floor) = args
        .site
        .as_ref()
        .and_then(|_| roomsense::eval::site::floor_accuracy(&out))
    {
        println!(
            "Per frame, the floor of the k-NN place: {:.1} % right",
            floor * 100.0
        );
    }
    if let Some(path) = &args.json {
        let mut report = serde_json::to_value(JsonReport::new(&out))?;
        // What made these numbers, so a JSON file on its own can be rerun.
        // Scores from dumps carry their descriptors' names only.
        let descriptors: Vec<serde_json::Value> = if args.scores.is_empty() {
            spec.descriptors
                .iter()
                .map(|d| serde_json::json!({"name": d.name, "spec": d.spec.to_string()}))
                .collect()
        } else {
            out.sequences
                .iter()
                .map(|s| serde_json::json!({"name": s.descriptor, "from_scores": args.scores}))
                .collect()
        };
        report["provenance"] = serde_json::json!({
            "roomsense": env!("CARGO_PKG_VERSION"),
            "command": std::env::args().collect::<Vec<_>>(),
            "seed": spec.seed,
            "descriptors": descriptors,
            "processing_width": spec.processing_width,
        });
        let json = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, json).with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(dir) = &args.plots {
        for p in plots::write_all(&out, dir, args.seed)? {
            eprintln!("wrote {}", p.display());
        }
    }
    Ok(())
}

fn spec_from_args(args: &EvalArgs) -> anyhow::Result<EvalSpec> {
    // Said here: clap's `requires` lets a flag through beside --data.
    if args.pool_scores && args.scores.is_empty() {
        bail!(
            "--pool-scores pools the dumps given to --scores: name them (--scores A.json B.json ...)"
        );
    }
    if args.site.is_none() && !args.queries.is_empty() && args.gallery.is_empty() {
        bail!(
            "--queries needs --gallery CSV (train and enrol from it) or --site DIR (an enrolled site)"
        );
    }
    let data = if !args.gallery.is_empty() || args.site.is_some() {
        EvalData::Explicit {
            gallery: args.gallery.clone(),
            queries: args.queries.clone(),
        }
    } else if !args.data.is_empty() {
        let protocol =
            Protocol::from_str(&args.protocol).map_err(|e| anyhow!("--protocol: {e}"))?;
        EvalData::Protocol {
            csvs: args.data.clone(),
            protocol,
        }
    } else if !args.scores.is_empty() {
        EvalData::Explicit {
            gallery: Vec::new(),
            queries: Vec::new(),
        }
    } else {
        bail!(
            "say which frames to evaluate: --data CSV (with --protocol), --gallery CSV --queries CSV, or --scores FILE.json"
        );
    };
    let cmd = CmdSpec {
        reading: match args.cmd_reading.as_str() {
            "per-frame" => CmdReading::PerFrame,
            "learned" => CmdReading::Learned,
            other => bail!("--cmd-reading: unknown reading {other:?} (known: per-frame, learned)"),
        },
        part_len: args.cmd_part_len,
        gain: match args.cmd_gain.as_str() {
            "paper" => CmdGain::Paper,
            "none" => CmdGain::None,
            other => bail!("--cmd-gain: unknown gain {other:?} (known: paper, none)"),
        },
        ..CmdSpec::default()
    };
    cmd.validate(args.codebook_k).map_err(|e| {
        anyhow!(
            "--cmd-{}",
            e.to_string()
                .trim_start_matches('`')
                .replace('`', "")
                .replace('_', "-")
        )
    })?;
    let mut descriptors = Vec::new();
    for name in &args.descriptor {
        let spec = if name == "default" {
            daemon_default()
        } else {
            let mut spec = DescriptorSpec::from_str(name)
                .map_err(|e| anyhow!("--descriptor: {e}, or default"))?;
            spec.cmd = cmd;
            if !name.contains("+k") {
                spec.k = args.codebook_k;
            }
            spec
        };
        cmd.validate(spec.k)
            .map_err(|e| anyhow!("--cmd-{} {}", e.key.replace('_', "-"), e.problem))?;
        descriptors.push(DescriptorChoice {
            name: name.clone(),
            spec,
        });
    }
    let classifiers = args
        .classifier
        .iter()
        .map(|c| Classifier::from_str(c).map_err(|e| anyhow!("--classifier: {e}")))
        .collect::<anyhow::Result<Vec<_>>>()?;
    if args.k == 0 {
        bail!("--k must be at least 1");
    }
    let dsift = DsiftOptions {
        step: args.step,
        bin_size: args.bin,
    }
    .validate()
    .map_err(|e| {
        anyhow!(
            "--{} {}",
            if e.key == "bin_size" { "bin" } else { &e.key },
            e.problem
        )
    })?;
    let codebook = KmeansOptions {
        k: args.codebook_k,
        seed: args.seed,
        ..KmeansOptions::default()
    };
    codebook
        .validate()
        .map_err(|e| anyhow!("--codebook-k {}", e.problem))?;
    // Checked by clap: positive, finite, and not with --site or --scores.
    let window = args.window_seconds.map(|seconds| TemporalWindow {
        seconds,
        gallery: !args.window_queries_only,
    });
    // The shipped config's [capture.quality] is the default, so eval's
    // numbers are the same with or without it.
    let config = args
        .decision_config
        .as_deref()
        .map(roomsense::config::load)
        .transpose()?;
    Ok(EvalSpec {
        data,
        label: args.label.clone(),
        descriptors,
        classifiers,
        k: args.k,
        runs: args.runs.max(1),
        seed: args.seed,
        processing_width: args.width,
        dsift,
        codebook,
        codebook_sample: args.codebook_sample,
        svm: SvmSpec {
            c: args.svm_c,
            ..SvmSpec::default()
        },
        decision: config
            .as_ref()
            .map_or_else(DecisionOptions::default, |c| c.raw.decision.clone()),
        quality: config
            .as_ref()
            .map_or_else(QualitySpec::default, |c| c.capture.quality),
        target_precision: args.target_precision,
        selection: args.selection,
        floor_selection: args.floor_selection,
        dump_scores: args.dump_scores.clone(),
        pressure_sim: args.pressure_sim,
        window,
        confusers: confusers_of(args),
        pool_scores: args.pool_scores,
        start_into: args.start_into,
        buildings: args
            .buildings
            .as_deref()
            .map(roomsense::recognizer::buildings::Buildings::read)
            .transpose()?,
    })
}

/// The confusing-features experiment the arguments ask for, if any (clap
/// keeps the two apart).
fn confusers_of(args: &EvalArgs) -> Option<Confusers> {
    if let Some(threshold) = args.drop_confusing {
        return Some(Confusers::Landmarks(ConfusingLandmarks { threshold }));
    }
    args.suppress_confusing.map(|threshold| {
        Confusers::Words(ConfusingWords {
            threshold,
            relative: args.suppress_relative,
        })
    })
}
