//! The evaluation's printed tables and its JSON file.

use std::fmt::Write as _;

use serde::Serialize;

use super::protocol::WalkKind;
use super::sequence::{Rows, SequenceCounts};
use super::{Classifier, EvalOutput, PRECISION_AT};

#[derive(Debug, Serialize)]
pub struct JsonReport {
    pub label: String,
    pub protocol: String,
    pub folds: usize,
    pub gallery: usize,
    pub queries: usize,
    pub classes: usize,
    pub results: Vec<JsonCell>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub sequence: Vec<JsonSequence>,
    pub ms_per_frame: JsonTiming,
}

#[derive(Debug, Serialize)]
pub struct JsonSequence {
    pub descriptor: String,
    /// Per kind of walk ("route", "second-visit", "open-set").
    pub fixed: std::collections::BTreeMap<String, JsonSequenceCounts>,
    /// Nested leave-one-clip-out: held out.
    pub calibrated: std::collections::BTreeMap<String, JsonSequenceCounts>,
    pub target_precision: f64,
    pub chosen: std::collections::BTreeMap<String, usize>,
    /// Per run, each row's ceiling at each level (coverage as a share).
    pub ceilings: Vec<Vec<super::ceiling::LevelCeiling>>,
}

#[derive(Debug, Serialize)]
pub struct JsonSequenceCounts {
    pub clips: usize,
    pub frames: usize,
    pub announcements: usize,
    pub place_announcements: usize,
    pub group_announcements: usize,
    pub unsure_announcements: usize,
    pub floor_announcements: usize,
    pub right_floor_announcements: usize,
    pub place_precision: f64,
    pub precision: f64,
    pub place_coverage: f64,
    pub coverage: f64,
    pub median_delay_seconds: Option<f64>,
    pub median_place_delay_seconds: Option<f64>,
    pub clips_with_right_announcement: usize,
}

impl JsonSequenceCounts {
    fn rows(
        rows: &super::sequence::Rows,
    ) -> std::collections::BTreeMap<String, JsonSequenceCounts> {
        rows.present()
            .map(|(k, c)| {
                let key = serde_json::to_value(k)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_owned))
                    .unwrap_or_default();
                (key, JsonSequenceCounts::new(c))
            })
            .collect()
    }

    fn new(c: &super::sequence::SequenceCounts) -> JsonSequenceCounts {
        JsonSequenceCounts {
            clips: c.clips,
            frames: c.frames,
            announcements: c.place_announcements + c.group_announcements + c.unsure_announcements,
            place_announcements: c.place_announcements,
            group_announcements: c.group_announcements,
            unsure_announcements: c.unsure_announcements,
            floor_announcements: c.floor_announcements,
            right_floor_announcements: c.right_floors,
            place_precision: c.place_precision(),
            precision: c.precision(),
            place_coverage: c.place_coverage(),
            coverage: c.coverage(),
            median_delay_seconds: c.median_delay(),
            median_place_delay_seconds: c.median_place_delay(),
            clips_with_right_announcement: c.delays.len(),
        }
    }
}

#[derive(Debug, Serialize)]
pub struct JsonCell {
    pub descriptor: String,
    pub classifier: String,
    pub k: Option<usize>,
    pub accuracy: JsonAccuracy,
    /// Eq. 8 at N = 1, 5, 10; null for the SVM, which ranks no gallery frames.
    pub precision_at: Option<std::collections::BTreeMap<String, f64>>,
    pub balanced_accuracy: f64,
    pub per_class: std::collections::BTreeMap<String, Option<f64>>,
}

#[derive(Debug, Serialize)]
pub struct JsonAccuracy {
    pub mean: f64,
    pub std: f64,
    pub runs: Vec<f64>,
}

#[derive(Debug, Serialize)]
pub struct JsonTiming {
    pub decode: f64,
    pub dsift: f64,
    pub encoding: std::collections::BTreeMap<String, f64>,
    pub matching: std::collections::BTreeMap<String, f64>,
    pub codebook_training_seconds: f64,
    pub total_seconds: f64,
}

impl JsonReport {
    pub fn new(out: &EvalOutput) -> JsonReport {
        let results = out
            .cells
            .iter()
            .map(|c| {
                let (mean, std) = c.accuracy_mean_std();
                JsonCell {
                    descriptor: c.descriptor.clone(),
                    classifier: c.classifier.name().to_owned(),
                    k: (c.classifier == Classifier::Knn).then_some(out.k),
                    accuracy: JsonAccuracy {
                        mean,
                        std,
                        runs: c.accuracy.clone(),
                    },
                    precision_at: c.precision_at.map(|p| {
                        PRECISION_AT
                            .iter()
                            .zip(p)
                            .map(|(n, v)| (n.to_string(), v))
                            .collect()
                    }),
                    balanced_accuracy: c.confusion.balanced_accuracy(),
                    per_class: out
                        .classes
                        .iter()
                        .enumerate()
                        .map(|(i, name)| (name.clone(), c.confusion.class_accuracy(i)))
                        .collect(),
                }
            })
            .collect();
        JsonReport {
            label: out.label.clone(),
            protocol: out.protocol.clone(),
            folds: out.folds,
            gallery: out.gallery,
            queries: out.queries,
            classes: out.classes.len(),
            results,
            sequence: out
                .sequences
                .iter()
                .map(|q| JsonSequence {
                    descriptor: q.descriptor.clone(),
                    fixed: JsonSequenceCounts::rows(&q.fixed),
                    calibrated: JsonSequenceCounts::rows(&q.calibrated),
                    target_precision: out.target_precision,
                    chosen: q.chosen.clone(),
                    ceilings: q.ceilings.clone(),
                })
                .collect(),
            ms_per_frame: JsonTiming {
                decode: out.timing.decode * 1e3,
                dsift: out.timing.dsift * 1e3,
                encoding: out
                    .timing
                    .encode
                    .iter()
                    .map(|(k, v)| (k.clone(), v * 1e3))
                    .collect(),
                matching: out
                    .timing
                    .knn_match
                    .iter()
                    .map(|(k, v)| (k.clone(), v * 1e3))
                    .collect(),
                codebook_training_seconds: out.timing.codebook_training_seconds,
                total_seconds: out.timing.total_seconds,
            },
        }
    }
}

fn pct(v: f64) -> String {
    format!("{:.1}", v * 100.0)
}

fn render_sequences(out: &EvalOutput, s: &mut String) {
    let clips = |kind| {
        out.sequences
            .first()
            .map_or(0, |q| q.fixed.get(kind).clips / out.runs.max(1))
    };
    let _ = writeln!(
        s,
        "\nSequence protocol ({}): walks replayed through the decision filter, {} run(s); one row per kind of walk, never pooled:",
        out.protocol, out.runs
    );
    for kind in WalkKind::ALL {
        if clips(kind) > 0 {
            let _ = writeln!(s, "  {:<17} {:>4} clips", kind.name(), clips(kind));
        }
    }
    let _ = writeln!(
        s,
        "precision = right announcements / announcements naming something; coverage = frames whose last announcement was right;"
    );
    let _ = writeln!(
        s,
        "place = exact place only, any = place, floor or kind of area; floor = floor announcements (right); delay = median s to the first right one\n"
    );
    let _ = writeln!(
        s,
        "{:<20}{:<12}{:<18}{:>6}{:>10}{:>7}{:>7}{:>9}{:>8}{:>8}{:>7}{:>9}{:>9}",
        "descriptor",
        "decision",
        "walks",
        "place",
        "floor",
        "area",
        "unsure",
        "prec.pl",
        "prec",
        "cov.pl",
        "cov",
        "delay.pl",
        "delay"
    );
    let fmt_delay = |d: Option<f64>| d.map_or("-".to_owned(), |v| format!("{v:.0}"));
    let row =
        |s: &mut String, descriptor: &str, decision: &str, kind: WalkKind, c: &SequenceCounts| {
            let _ = writeln!(
                s,
                "{:<20}{:<12}{:<18}{:>6}{:>10}{:>7}{:>7}{:>9}{:>8}{:>8}{:>7}{:>9}{:>9}",
                descriptor,
                decision,
                kind.name(),
                c.place_announcements,
                format!("{} ({})", c.floor_announcements, c.right_floors),
                c.group_announcements - c.floor_announcements,
                c.unsure_announcements,
                pct(c.place_precision()),
                pct(c.precision()),
                pct(c.place_coverage()),
                pct(c.coverage()),
                fmt_delay(c.median_place_delay()),
                fmt_delay(c.median_delay()),
            );
        };
    for q in &out.sequences {
        for (name, rows) in [("defaults", &q.fixed), ("calibrated", &q.calibrated)] {
            for (kind, c) in rows.present() {
                row(s, &q.descriptor, name, kind, c);
            }
        }
        let _ = writeln!(
            s,
            "  calibrated = nested leave-one-clip-out (held out): each clip replayed with the setting under which the worst row of the\n  other clips reaches {:.0}% precision at {}. Chosen, per held-out clip:",
            out.target_precision * 100.0,
            chosen_by(q.selection.0, "the best mean coverage", "clips"),
        );
        for (k, v) in &q.chosen {
            let _ = writeln!(s, "    {v:>3} x {k}");
        }
        render_ceilings(q, out.target_precision, s);
        if !q.walks.is_empty() {
            render_walks(q, s);
        }
        if let Some((o, rows)) = &q.on_all {
            let _ = writeln!(
                s,
                "  calibrated on all clips at once (not held out; the source of the daemon's defaults): {}",
                super::sequence::describe(o),
            );
            for (kind, c) in rows.present() {
                row(s, &q.descriptor, "on all", kind, c);
            }
        }
    }
}

/// What a calibration maximised, by `rule`.
fn chosen_by(rule: super::select::Rule, most: &str, over: &str) -> String {
    match rule {
        super::select::Rule::Best => most.to_owned(),
        super::select::Rule::OneStandardError => {
            format!(
                "the fewest places and floors said within one standard error (over {over}) of {most}"
            )
        }
    }
}

/// Each row's ceiling ([`super::ceiling`]): whether a row falls short for
/// its decision or for its scores.
fn render_ceilings(q: &super::SequenceResult, target: f64, s: &mut String) {
    if q.ceilings.iter().all(Vec::is_empty) {
        return;
    }
    let _ = writeln!(
        s,
        "  ceiling = the most a decision could cover from these scores: each walk's majority (the class its frames most often\n  rank first) said from its first frame, on the walks ranked highest by agreement (the majority's share of frames) or by\n  mean margin, as many as keep {:.0}% precision; every right = all walks whose majority is right, none wrong:",
        target * 100.0
    );
    let _ = writeln!(
        s,
        "  {:<8}{:<18}{:<14}{:>7}{:>12}{:>13}{:>10}",
        "run", "walks", "level", "right", "every right", "by agreement", "by margin"
    );
    for (run, rows) in q.ceilings.iter().enumerate() {
        for r in rows {
            let _ = writeln!(
                s,
                "  {:<8}{:<18}{:<14}{:>7}{:>12}{:>13}{:>10}",
                run,
                r.kind.name(),
                r.level.name(),
                format!("{}/{}", r.right_walks, r.walks),
                pct(r.every_right),
                pct(r.by_agreement),
                pct(r.by_margin),
            );
        }
    }
}

fn render_walks(q: &super::SequenceResult, s: &mut String) {
    let _ = writeln!(
        s,
        "\n  Walks of three floors (an enrolled route, then two second visits; lift and stair rides between), decision defaults:\n  named = place and floor announcements (right), prec.named their precision, cov.floor = frames whose last announcement\n  named the right floor or place, cov = right at any level"
    );
    let _ = writeln!(
        s,
        "  {:<16}{:<18}{:>7}{:>10}{:>7}{:>7}{:>12}{:>10}{:>11}{:>8}",
        "barometer",
        "clips",
        "frames",
        "named",
        "area",
        "unsure",
        "prec.named",
        "prec",
        "cov.floor",
        "cov"
    );
    let calibrated = &q.walks_calibrated;
    let mut ways: Vec<(String, &Rows)> = q
        .walks
        .iter()
        .map(|(way, rows)| (way.name().to_owned(), rows))
        .collect();
    if !calibrated.chosen.is_empty() {
        ways.push(("held out".into(), &calibrated.nested));
        // Each codebook alone too, where there are several: the target
        // holds on the worst of them, not on their pool.
        if calibrated.of_dump.len() > 1 {
            for (r, rows) in calibrated.of_dump.iter().enumerate() {
                ways.push((format!("held out, run {r}"), rows));
            }
        }
    }
    for (way, rows) in ways {
        for (kind, c) in rows.present() {
            let named = c.place_announcements + c.floor_announcements;
            let _ = writeln!(
                s,
                "  {:<16}{:<18}{:>7}{:>10}{:>7}{:>7}{:>12}{:>10}{:>11}{:>8}",
                way,
                kind.name(),
                c.frames,
                format!("{named} ({})", c.right_places + c.right_floors),
                c.group_announcements - c.floor_announcements,
                c.unsure_announcements,
                pct(c.floor_precision()),
                pct(c.precision()),
                pct(c.floor_coverage()),
                pct(c.coverage()),
            );
        }
    }
    if !q.walks_calibrated.chosen.is_empty() {
        let _ = writeln!(
            s,
            "  held out = with barometer, the floor level's settings chosen leave-one-walk-out (walks sharing a clip left out\n  together) for the worst row of every run's (codebook's) own walks reaching the target named precision and {};\n  run N = the walks of one run (dump) alone. Chosen, per walk:",
            chosen_by(
                q.selection.1,
                "the most second-visit floor coverage",
                "walks"
            ),
        );
        for (setting, n) in &q.walks_calibrated.chosen {
            let _ = writeln!(s, "    {n} x {setting}");
        }
    }
}

/// The human-readable report: Table 1, precision at N, per-class accuracy, timings.
pub fn render(out: &EvalOutput) -> String {
    let mut s = String::new();
    // Per-frame cells first (a site's test walk has both), then the walks.
    if !out.cells.is_empty() {
        render_cells(out, &mut s);
    }
    if !out.sequences.is_empty() {
        render_sequences(out, &mut s);
    }
    render_timing(out, &mut s);
    s
}

/// Table 1, precision at N and the per-class accuracies.
fn render_cells(out: &EvalOutput, s: &mut String) {
    let descriptors: Vec<&str> = {
        let mut d: Vec<&str> = Vec::new();
        for c in &out.cells {
            if !d.contains(&c.descriptor.as_str()) {
                d.push(&c.descriptor);
            }
        }
        d
    };
    let classifiers: Vec<Classifier> = {
        let mut v: Vec<Classifier> = Vec::new();
        for c in &out.cells {
            if !v.contains(&c.classifier) {
                v.push(c.classifier);
            }
        }
        v
    };
    let _ = writeln!(
        s,
        "\nTable 1: {} accuracy (%), protocol {}, {} fold(s), gallery {}, queries {}, {} classes, {} run(s){}",
        out.label,
        out.protocol,
        out.folds,
        out.gallery,
        out.queries,
        out.classes.len(),
        out.runs,
        if out.runs > 1 {
            " (mean ± std over codebook seeds)"
        } else {
            ""
        }
    );
    let _ = write!(s, "{:<14}", "descriptor");
    for c in &classifiers {
        let head = match c {
            Classifier::Knn => format!("k-NN (k={})", out.k),
            Classifier::Svm => "SVM".to_owned(),
        };
        let _ = write!(s, "{head:>18}");
    }
    let _ = writeln!(s);
    for d in &descriptors {
        let _ = write!(s, "{d:<14}");
        for c in &classifiers {
            match out
                .cells
                .iter()
                .find(|x| x.descriptor == *d && x.classifier == *c)
            {
                Some(cell) => {
                    let (m, sd) = cell.accuracy_mean_std();
                    let _ = write!(s, "{:>18}", format!("{} ± {}", pct(m), pct(sd)));
                }
                None => {
                    let _ = write!(s, "{:>18}", "-");
                }
            }
        }
        let _ = writeln!(s);
    }

    if out.cells.iter().any(|c| c.precision_at.is_some()) {
        let _ = writeln!(s, "\nPrecision at N (Eq. 8, k-NN ranking, %)");
        let _ = writeln!(
            s,
            "{:<14}{:>8}{:>8}{:>8}",
            "descriptor", "P@1", "P@5", "P@10"
        );
        for cell in out.cells.iter().filter(|c| c.precision_at.is_some()) {
            if let Some(p) = cell.precision_at {
                let _ = writeln!(
                    s,
                    "{:<14}{:>8}{:>8}{:>8}",
                    cell.descriptor,
                    pct(p[0]),
                    pct(p[1]),
                    pct(p[2])
                );
            }
        }
    }

    let _ = writeln!(
        s,
        "\nPer-class accuracy (%, all runs; n = queries per class and run)"
    );
    let name_w = out
        .classes
        .iter()
        .map(String::len)
        .max()
        .unwrap_or(5)
        .clamp(5, 40)
        + 2;
    let _ = write!(s, "{:<name_w$}{:>5}", "class", "n");
    for cell in &out.cells {
        let _ = write!(
            s,
            "{:>12}",
            format!("{}/{}", cell.descriptor, cell.classifier.name())
        );
    }
    let _ = writeln!(s);
    for (i, name) in out.classes.iter().enumerate() {
        let Some(first) = out.cells.first() else {
            break;
        };
        let support = first.confusion.support(i) / out.runs as u32;
        if support == 0 {
            continue;
        }
        let _ = write!(s, "{name:<name_w$}{support:>5}");
        for cell in &out.cells {
            let v = cell.confusion.class_accuracy(i).map_or("-".into(), pct);
            let _ = write!(s, "{v:>12}");
        }
        let _ = writeln!(s);
    }
    let _ = write!(s, "{:<name_w$}{:>5}", "balanced", "");
    for cell in &out.cells {
        let _ = write!(s, "{:>12}", pct(cell.confusion.balanced_accuracy()));
    }
    let _ = writeln!(s);
}

fn render_timing(out: &EvalOutput, s: &mut String) {
    let t = &out.timing;
    let _ = writeln!(
        s,
        "\nTime per frame (ms, one core): decode {:.2}, dense SIFT {:.2}",
        t.decode * 1e3,
        t.dsift * 1e3
    );
    for (name, secs) in &t.encode {
        match t.knn_match.get(name) {
            Some(m) => {
                let _ = writeln!(
                    s,
                    "  {name}: encoding {:.2}, k-NN matching against {} gallery frames {:.3}",
                    secs * 1e3,
                    out.gallery,
                    m * 1e3
                );
            }
            None => {
                let _ = writeln!(s, "  {name}: encoding {:.2}", secs * 1e3);
            }
        }
    }
    let _ = writeln!(
        s,
        "Codebook training: {:.1} s per run; whole evaluation {:.1} s",
        t.codebook_training_seconds, t.total_seconds
    );
}
