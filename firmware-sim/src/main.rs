//! `eepnet-firmware-sim`: the firmware image's frame on static buffers, measured.
//!
//! ```text
//! eepnet-firmware-sim report [--check] [--budget FILE] [--data DIR] [--recordings DIR]
//! eepnet-firmware-sim frame --scenario NAME --record FILE      (one frame; what callgrind runs)
//! ```
//!
//! `report` records two real frames with `eepnet record` (building eepnet-host in the dev
//! profile once), runs every scenario in-process (stack painted,
//! allocations counted) and under `valgrind --tool=callgrind` (instructions per stage), and
//! prints the table and, as the last line, one JSON object. `--check` exits 1 when a number
//! exceeds a limit of `budget.toml`.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::sync::Mutex;

use eepnet_firmware_sim::frame::{self, FrameOutcome};
use eepnet_firmware_sim::harness::alloc::CountingAlloc;
use eepnet_firmware_sim::harness::measure::{measure_frame, run_frame_plain, FrameRun};
use eepnet_firmware_sim::harness::recording::RecordMeta;
use eepnet_firmware_sim::harness::scenarios::{prepare, Scenario};
use eepnet_firmware_sim::{InputStorage, Storage, CONFIG, WORKSPACE_BUDGET_BYTES};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

/// The image's working memory: the workspace for `CONFIG`, in `.bss`.
static WORKSPACE: Mutex<Storage> = Mutex::new(Storage::new());
/// The image's input buffers (sweep, posed sweep, image, features, weights), in `.bss`.
static INPUTS: Mutex<InputStorage> = Mutex::new(InputStorage::new());

/// The real frames the report records: (id, perturbation seed).
const FRAMES: [(&str, u64); 2] = [("000000", 7), ("000001", 8)];

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let r = match args.first().map(String::as_str) {
        Some("report") => report(&args[1..]),
        Some("frame") => frame_cmd(&args[1..]),
        _ => Err(
            "usage: eepnet-firmware-sim report [--check] [--budget FILE] [--data DIR] \
                  [--recordings DIR] | frame --scenario NAME --record FILE"
                .into(),
        ),
    };
    match r {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn opt<'a>(args: &'a [String], name: &str) -> Option<&'a str> {
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map(String::as_str)
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

fn prepare_static(s: Scenario, record: &Path) -> Result<RecordMeta, String> {
    let bytes = std::fs::read(record).map_err(|e| format!("{}: {e}", record.display()))?;
    let mut inputs = INPUTS.lock().map_err(|_| "input lock poisoned")?;
    let mut ws = WORKSPACE.lock().map_err(|_| "workspace lock poisoned")?;
    prepare(s, &bytes, &mut inputs, &mut ws).map_err(|e| format!("{}: {e}", record.display()))
}

fn describe(o: &FrameOutcome) -> String {
    match &o.result {
        Ok(r) => format!(
            "pose, {} inliers of {}, {} iterations",
            r.ransac.map_or(0, |x| x.inliers),
            r.correspondences,
            r.ransac.map_or(0, |x| x.iterations)
        ),
        Err(e) => format!("error after stage {}: {e}", o.stages_run),
    }
}

/// `frame`: one frame of one scenario, on the statics, on this thread (for callgrind).
fn frame_cmd(args: &[String]) -> Result<ExitCode, String> {
    let names: Vec<&str> = Scenario::ALL.iter().map(|s| s.name()).collect();
    let s = opt(args, "--scenario")
        .and_then(Scenario::parse)
        .ok_or_else(|| format!("--scenario must be one of {}", names.join(", ")))?;
    let record = PathBuf::from(opt(args, "--record").ok_or("--record FILE is required")?);
    let meta = prepare_static(s, &record)?;
    let o = run_frame_plain(&WORKSPACE, &INPUTS, meta)?;
    let window = meta.window.map_or("no window".to_string(), |w| {
        format!(
            "window of {} columns from {} of {}",
            w.width, w.start, w.map_width
        )
    });
    println!(
        "{}: {window}, edges {} + {}, {} matches, {} correspondences, {}",
        s.name(),
        o.edges.0,
        o.edges.1,
        o.matches,
        o.correspondences,
        describe(&o)
    );
    Ok(ExitCode::SUCCESS)
}

/// `key = value` lines of one `[section]` of a small TOML file.
fn toml_section(text: &str, section: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut inside = false;
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.starts_with('[') {
            inside = line == format!("[{section}]");
        } else if inside {
            if let Some((k, v)) = line.split_once('=') {
                out.push((k.trim().to_string(), v.trim().trim_matches('"').to_string()));
            }
        }
    }
    out
}

fn toml_f64(sec: &[(String, String)], key: &str, file: &Path) -> Result<f64, String> {
    sec.iter()
        .find(|(k, _)| k == key)
        .ok_or_else(|| format!("{}: missing {key}", file.display()))?
        .1
        .parse()
        .map_err(|_| format!("{}: {key} is not a number", file.display()))
}

/// Instructions per stage ([`frame::STAGES`] order) from one callgrind run of `frame`.
fn callgrind(
    exe: &Path,
    s: Scenario,
    record: &Path,
    out_dir: &Path,
) -> Result<[u64; frame::STAGES.len()], String> {
    let out = out_dir.join(format!(
        "callgrind.{}.{}.out",
        s.name(),
        record.file_stem().and_then(|f| f.to_str()).unwrap_or("rec")
    ));
    // Collecting only inside the frame: the worst case's preparation runs the front end too.
    let status = Command::new("valgrind")
        .arg("--tool=callgrind")
        .arg("--toggle-collect=*frame::process_frame*")
        .arg(format!("--callgrind-out-file={}", out.display()))
        .arg(exe)
        .args(["frame", "--scenario", s.name(), "--record"])
        .arg(record)
        .output()
        .map_err(|e| format!("running valgrind (is it installed?): {e}"))?;
    if !status.status.success() {
        return Err(format!(
            "valgrind on scenario {} failed: {}",
            s.name(),
            String::from_utf8_lossy(&status.stderr)
        ));
    }
    let ann = Command::new("callgrind_annotate")
        .args([
            "--inclusive=yes",
            "--threshold=100",
            "--auto=no",
            "--tree=caller",
        ])
        .arg(&out)
        .output()
        .map_err(|e| format!("running callgrind_annotate: {e}"))?;
    let text = String::from_utf8_lossy(&ann.stdout);
    Ok(frame::STAGES.map(|st| calls_into(&text, frame::stage_function(st))))
}

/// One line of `callgrind_annotate --tree=caller`: `COUNT (PERCENT)  MARK  FILE:FUNCTION ...`,
/// as (count, mark, the rest); the mark is `*` for a (file, function) pair's own line and `<`
/// for one of its callers.
fn tree_line(l: &str) -> Option<(u64, char, &str)> {
    let l = l.trim_start();
    let end = l.find(|c: char| !(c.is_ascii_digit() || c == ','))?;
    let n = l[..end].replace(',', "").parse().ok()?;
    let mut rest = l[end..].trim_start();
    if rest.starts_with('(') {
        rest = &rest[rest.find(')')? + 1..];
    }
    let mut chars = rest.trim_start().chars();
    let mark = chars.next()?;
    Some((n, mark, chars.as_str().trim_start()))
}

/// The inclusive instruction count of the function whose path ends in `::name`: the sum of the
/// calls into it. `--tree=caller` prints one block per (source file, function) pair, its
/// callers (`<`, each with the inclusive cost of its calls) above its own line (`*`); code
/// inlined into the function from other files makes blocks of their own without callers, whose
/// cost the calls already hold, so summing the functions' own lines would count it twice.
fn calls_into(text: &str, name: &str) -> u64 {
    let needle = format!("::{name}");
    let names_it = |rest: &str| {
        rest.split(&needle)
            .nth(1)
            .is_some_and(|r| !r.starts_with(|c: char| c.is_alphanumeric() || c == '_'))
    };
    let mut total = 0;
    for block in text.split("\n\n") {
        let lines: Vec<(u64, char, &str)> = block.lines().filter_map(tree_line).collect();
        if lines.iter().any(|&(_, m, rest)| m == '*' && names_it(rest)) {
            total += lines
                .iter()
                .filter(|&&(_, m, _)| m == '<')
                .map(|&(n, _, _)| n)
                .sum::<u64>();
        }
    }
    total
}

/// Sizes of ELF sections and of named symbols, via binutils `size` and `nm`.
fn elf_sizes(exe: &Path) -> (Option<u64>, Option<u64>, Option<u64>, Option<u64>) {
    let run = |cmd: &str, args: &[&str]| -> String {
        Command::new(cmd)
            .args(args)
            .arg(exe)
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
            .unwrap_or_default()
    };
    let size = run("size", &["-A"]);
    let sect = |name: &str| {
        size.lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u64>().ok())
    };
    let nm = run("nm", &["-S", "--defined-only"]);
    let sym = |name: &str| {
        nm.lines()
            .filter(|l| l.contains(name))
            .filter_map(|l| l.split_whitespace().nth(1))
            .filter_map(|v| u64::from_str_radix(v, 16).ok())
            .max()
    };
    (
        sect(".bss"),
        sect(".data"),
        sym("eepnet_firmware_sim9WORKSPACE"),
        sym("eepnet_firmware_sim6INPUTS"),
    )
}

/// Records the frames afresh (running `eepnet record` through cargo, dev profile: about a second
/// a frame once eepnet-host is built), so a recording never outlives the host code that made it.
fn ensure_recordings(dir: &Path, data: &Path) -> Result<Vec<PathBuf>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut out = Vec::new();
    for (id, seed) in FRAMES {
        let f = dir.join(format!("kitti-{id}-seed{seed}.rec"));
        {
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            eprintln!(
                "recording frame {id} of {} into {}",
                data.display(),
                f.display()
            );
            let st = Command::new(cargo)
                .current_dir(workspace_root())
                .args([
                    "run",
                    "-q",
                    "-p",
                    "eepnet-host",
                    "--bin",
                    "eepnet",
                    "--",
                    "record",
                ])
                .arg("--data")
                .arg(data)
                .args(["--frame", id, "--perturb-seed", &seed.to_string(), "--out"])
                .arg(&f)
                .status()
                .map_err(|e| format!("running cargo for eepnet record: {e}"))?;
            if !st.success() {
                return Err(format!("eepnet record of frame {id} failed"));
            }
        }
        out.push(f);
    }
    Ok(out)
}

struct Row {
    name: String,
    run: FrameRun,
    /// Instructions per stage ([`frame::STAGES`] order; 0 for a stage the frame did not run).
    ir: [u64; frame::STAGES.len()],
    /// Whether the frame ran the window stage (its inputs carried a window).
    windowed: bool,
}

impl Row {
    /// Instructions of the whole frame.
    fn total(&self) -> u64 {
        self.ir.iter().sum()
    }
}

/// The row of most instructions among `rows` that `pick` keeps, as (instructions, scenario).
fn worst_of(rows: &[Row], pick: impl Fn(&Row) -> bool) -> Option<(u64, &str)> {
    rows.iter()
        .filter(|r| pick(r))
        .map(|r| (r.total(), r.name.as_str()))
        .max_by_key(|&(ir, _)| ir)
}

/// The worst of `rows` per stage ([`frame::STAGES`] order): `of` picks a row's number for
/// stage `i`.
fn worst_per_stage<T: Ord + Default + Copy>(
    rows: &[Row],
    of: impl Fn(&Row, usize) -> T,
) -> [T; frame::STAGES.len()] {
    std::array::from_fn(|i| rows.iter().map(|r| of(r, i)).max().unwrap_or_default())
}

/// `budget.toml`: the limits, the targets and the target core's instructions-to-time model.
struct Budget {
    path: PathBuf,
    limits: Vec<(String, String)>,
    targets: Vec<(String, String)>,
    core_name: String,
    clock_ghz: f64,
    ipc: f64,
    isa: f64,
}

impl Budget {
    fn load(path: PathBuf) -> Result<Self, String> {
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let core = toml_section(&text, "target_core");
        let core_name = core
            .iter()
            .find(|(k, _)| k == "name")
            .map_or("target core".to_string(), |(_, v)| v.clone());
        Ok(Self {
            limits: toml_section(&text, "limits"),
            targets: toml_section(&text, "targets"),
            clock_ghz: toml_f64(&core, "clock_ghz", &path)?,
            ipc: toml_f64(&core, "ipc", &path)?,
            isa: toml_f64(&core, "isa_factor", &path)?,
            core_name,
            path,
        })
    }

    /// The latency bound of `ir` x86-64 instructions on the target core, ms.
    fn ms(&self, ir: u64) -> f64 {
        ir as f64 * self.isa / (self.ipc * self.clock_ghz * 1e6)
    }

    fn limit(&self, key: &str) -> Result<f64, String> {
        toml_f64(&self.limits, key, &self.path)
    }

    fn target(&self, key: &str) -> Result<f64, String> {
        toml_f64(&self.targets, key, &self.path)
    }
}

/// The replay of a recorded frame must reproduce the host's result bit for bit.
fn check_replay(run: &FrameRun, meta: &RecordMeta, rec: &Path) -> Result<(), String> {
    let same = match &run.outcome.result {
        Ok(r) => {
            let p = r.pose.to_row_major_4x4();
            p[..12] == meta.host_pose[..] && r.ransac.map_or(0, |x| x.inliers) == meta.host_inliers
        }
        Err(_) => false,
    };
    if same {
        Ok(())
    } else {
        Err(format!(
            "{}: the simulator's result differs from the host's",
            rec.display()
        ))
    }
}

/// Every scenario of the report: each recording as it is, then the built ones on the first.
fn report_jobs(recs: &[PathBuf]) -> Vec<(Scenario, PathBuf)> {
    let mut jobs: Vec<(Scenario, PathBuf)> = recs
        .iter()
        .map(|r| (Scenario::Recorded, r.clone()))
        .collect();
    for s in [
        Scenario::Worst,
        Scenario::WorstCorridor,
        Scenario::WorstPrior,
        Scenario::NoPrior,
        Scenario::NoPriorWindow,
        Scenario::Empty,
        Scenario::Nan,
    ] {
        jobs.push((s, recs[0].clone()));
    }
    jobs
}

/// Runs each job in-process (stack, allocations, the replay check) and under callgrind
/// (instructions per stage).
fn measure_jobs(
    exe: &Path,
    jobs: &[(Scenario, PathBuf)],
    out_dir: &Path,
) -> Result<Vec<Row>, String> {
    let mut rows = Vec::new();
    for (s, rec) in jobs {
        let meta = prepare_static(*s, rec)?;
        let run = measure_frame(&WORKSPACE, &INPUTS, meta)?;
        if *s == Scenario::Recorded && meta.host_ok {
            check_replay(&run, &meta, rec)?;
        }
        let ir = callgrind(exe, *s, rec, out_dir)?;
        let stem = rec.file_stem().and_then(|f| f.to_str()).unwrap_or("");
        rows.push(Row {
            name: format!("{} ({stem})", s.name()),
            run,
            ir,
            windowed: meta.window.is_some(),
        });
        eprintln!("measured {} on {stem}", s.name());
    }
    Ok(rows)
}

/// The image's static memory, from its ELF (the types' sizes where a symbol is missing).
struct Statics {
    bss: Option<u64>,
    data: Option<u64>,
    workspace: u64,
    inputs: u64,
}

impl Statics {
    fn of(exe: &Path) -> Self {
        let (bss, data, ws_sym, in_sym) = elf_sizes(exe);
        Self {
            bss,
            data,
            workspace: ws_sym.unwrap_or(std::mem::size_of::<Mutex<Storage>>() as u64),
            inputs: in_sym.unwrap_or(std::mem::size_of::<Mutex<InputStorage>>() as u64),
        }
    }
}

/// The table of the scenarios, one row each.
fn print_scenarios(rows: &[Row], budget: &Budget) {
    println!("Firmware simulator: {} , Config::KITTI with the level rig prior (geometry first; 64 x 1024 map, 160 x 512 crop, N_r = N_c = 3000, C = 64, corridors of 12 px)", budget.core_name);
    println!(
        "latency bound = x86-64 instructions (callgrind) x {} / ({} IPC x {} GHz)",
        budget.isa, budget.ipc, budget.clock_ghz
    );
    println!();
    let stage_cols: String = frame::STAGES
        .iter()
        .map(|st| format!(" {} Ir |", st.name()))
        .collect();
    println!("| scenario | result | edges r + c | matches |{stage_cols} total Ir | bound ms | peak stack B | heap calls |");
    println!(
        "|---|---|---|---|{}---|---|---|---|",
        "---|".repeat(frame::STAGES.len())
    );
    for r in rows {
        let total = r.total();
        let stage_ir: String = r.ir.iter().map(|n| format!(" {n} |")).collect();
        println!(
            "| {} | {} | {} + {} | {} |{stage_ir} {} | {:.1} | {} | {} |",
            r.name,
            describe(&r.run.outcome),
            r.run.outcome.edges.0,
            r.run.outcome.edges.1,
            r.run.outcome.matches,
            total,
            budget.ms(total),
            r.run.peak_stack_bytes,
            r.run.heap_allocations
        );
    }
}

/// The table of the stages (worst over the scenarios), the worst cases and the static memory.
fn print_stages(rows: &[Row], budget: &Budget, statics: &Statics) {
    let ws_bytes = statics.workspace;
    println!();
    println!("| stage | worst Ir | bound ms | worst stack B | static memory |");
    println!("|---|---|---|---|---|");
    let wir = worst_per_stage(rows, |r, i| r.ir[i]);
    let wst = worst_per_stage(rows, |r, i| r.run.stage_stack_bytes[i]);
    for (i, st) in frame::STAGES.iter().enumerate() {
        let mem = if i == 0 {
            format!("workspace {ws_bytes} B (shared by all stages)")
        } else {
            String::new()
        };
        println!(
            "| {} | {} | {:.1} | {} | {mem} |",
            st.name(),
            wir[i],
            budget.ms(wir[i]),
            wst[i]
        );
    }
    println!();
    for (what, w) in [
        ("without", worst_of(rows, |r| !r.windowed)),
        ("with", worst_of(rows, |r| r.windowed)),
    ] {
        match w {
            Some((ir, name)) => println!(
                "worst case {what} window: {ir} instructions, bound {:.1} ms ({name})",
                budget.ms(ir)
            ),
            None => println!("worst case {what} window: no such scenario"),
        }
    }
    println!(
        "static: workspace {ws_bytes} B (const fn {} B, budget {WORKSPACE_BUDGET_BYTES} B), input buffers {} B, image .bss {} B, .data {} B",
        CONFIG.workspace_bytes(),
        statics.inputs,
        statics.bss.map_or("?".into(), |v| v.to_string()),
        statics.data.map_or("?".into(), |v| v.to_string()),
    );
}

/// The frame-wide numbers the budget limits and the targets hold: heap calls, workspace,
/// peak stack, worst-case time.
fn frame_measures(rows: &[Row], budget: &Budget, statics: &Statics) -> [(&'static str, f64); 4] {
    let worst_ir = worst_of(rows, |_| true).map_or(0, |(ir, _)| ir);
    let peak_stack = rows
        .iter()
        .map(|r| r.run.peak_stack_bytes)
        .max()
        .unwrap_or(0);
    let heap: u64 = rows.iter().map(|r| r.run.heap_allocations).sum();
    [
        ("heap_allocations", heap as f64),
        ("workspace_bytes", statics.workspace as f64),
        ("peak_stack_bytes", peak_stack as f64),
        ("worst_case_ms", budget.ms(worst_ir)),
    ]
}

/// Checks every limit of the budget (per-stage instructions, worst over the scenarios, so that
/// one stage's regression fails even while another stage gets faster; then the frame-wide
/// measures), printing each target as met or MISSED and each violation; returns the
/// violations.
fn check_budget(
    rows: &[Row],
    budget: &Budget,
    measured: &[(&'static str, f64)],
) -> Result<Vec<String>, String> {
    let mut violations = Vec::new();
    let wir = worst_per_stage(rows, |r, i| r.ir[i]);
    for (i, st) in frame::STAGES.iter().enumerate() {
        let key = format!("{}_instructions", st.key());
        let lim = budget.limit(&key)?;
        if wir[i] as f64 > lim {
            violations.push(format!("{key} = {} exceeds the limit {lim}", wir[i]));
        }
    }
    for &(key, val) in measured {
        let lim = budget.limit(key)?;
        if val > lim {
            violations.push(format!("{key} = {val} exceeds the limit {lim}"));
        }
        let tgt = budget.target(key)?;
        println!(
            "target {key} <= {tgt}: {} ({val})",
            if val <= tgt { "met" } else { "MISSED" }
        );
    }
    for v in &violations {
        println!("BUDGET EXCEEDED: {v}");
    }
    Ok(violations)
}

/// One scenario as a JSON object.
fn scenario_json(r: &Row, budget: &Budget) -> String {
    let stages: Vec<String> = frame::STAGES
        .iter()
        .enumerate()
        .map(|(i, st)| {
            format!(
                "\"{}\":{{\"instructions\":{},\"ms\":{:.3}}}",
                st.key(),
                r.ir[i],
                budget.ms(r.ir[i])
            )
        })
        .collect();
    format!(
        "{{\"name\":\"{}\",\"ok\":{},\"instructions\":{},\"ms\":{:.3},\"stages\":{{{}}},\"peak_stack_bytes\":{},\"heap_allocations\":{}}}",
        r.name,
        r.run.outcome.result.is_ok(),
        r.total(),
        budget.ms(r.total()),
        stages.join(","),
        r.run.peak_stack_bytes,
        r.run.heap_allocations
    )
}

/// The report's last line: one JSON object with every number.
fn print_json(rows: &[Row], budget: &Budget, statics: &Statics, budget_ok: bool) {
    let worst_ir = worst_of(rows, |_| true).map_or(0, |(ir, _)| ir);
    let worst_window_ir = worst_of(rows, |r| r.windowed).map_or(0, |(ir, _)| ir);
    let peak_stack = rows
        .iter()
        .map(|r| r.run.peak_stack_bytes)
        .max()
        .unwrap_or(0);
    let heap: u64 = rows.iter().map(|r| r.run.heap_allocations).sum();
    let scen: Vec<String> = rows.iter().map(|r| scenario_json(r, budget)).collect();
    println!(
        "{{\"heap_allocations\":{heap},\"static_bytes\":{},\"input_static_bytes\":{},\"image_bss_bytes\":{},\"peak_stack_bytes\":{peak_stack},\"worst_case_instructions\":{worst_ir},\"worst_case_ms\":{:.3},\"worst_case_window_instructions\":{worst_window_ir},\"worst_case_window_ms\":{:.3},\"target_core\":\"{}\",\"clock_ghz\":{},\"ipc\":{},\"isa_factor\":{},\"budget_ok\":{budget_ok},\"scenarios\":[{}]}}",
        statics.workspace,
        statics.inputs,
        statics.bss.unwrap_or(0),
        budget.ms(worst_ir),
        budget.ms(worst_window_ir),
        budget.core_name,
        budget.clock_ghz,
        budget.ipc,
        budget.isa,
        scen.join(",")
    );
}

fn report(args: &[String]) -> Result<ExitCode, String> {
    let check = args.iter().any(|a| a == "--check");
    let budget_path = opt(args, "--budget")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("budget.toml"));
    let budget = Budget::load(budget_path)?;
    let exe = std::env::current_exe().map_err(|e| format!("own executable: {e}"))?;
    let exe_dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    let data = opt(args, "--data")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("../shared/data/kitti"));
    let rec_dir = opt(args, "--recordings")
        .map(PathBuf::from)
        .unwrap_or_else(|| exe_dir.join("fwsim-recordings"));
    let recs = ensure_recordings(&rec_dir, &data)?;
    let rows = measure_jobs(&exe, &report_jobs(&recs), &rec_dir)?;
    let statics = Statics::of(&exe);
    print_scenarios(&rows, &budget);
    print_stages(&rows, &budget, &statics);
    let measured = frame_measures(&rows, &budget, &statics);
    let violations = check_budget(&rows, &budget, &measured)?;
    print_json(&rows, &budget, &statics, violations.is_empty());
    Ok(if check && !violations.is_empty() {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shape of `callgrind_annotate --inclusive=yes --tree=caller` (valgrind 3.19).
    const TREE: &str = "\
 41,765,335 ( 6.55%)  *  /w/core/src/pipeline/registrar.rs:eepnet_firmware_sim::frame::process_frame

 41,765,319 ( 6.55%)  < /w/core/src/pipeline/registrar.rs:eepnet_firmware_sim::frame::process_frame (1x)
 41,765,319 ( 6.55%)  *  /w/core/src/pipeline/registrar.rs:eepnet_core::pipeline::registrar::Registrar::stage_front_end [/t/fw]

  7,517,232 ( 1.18%)  *  /w/core/src/frontend/edges.rs:eepnet_core::pipeline::registrar::Registrar::stage_front_end

        640 ( 0.00%)  < /w/core/src/pipeline/registrar.rs:eepnet_core::pipeline::registrar::Registrar::stage_front_end (1x)
        600 ( 0.00%)  < /w/core/src/pipeline/registrar.rs:eepnet_core::pipeline::registrar::Registrar::stage_pose (1x)
      1,240 ( 0.00%)  *  /w/core/src/pipeline/config.rs:eepnet_core::pipeline::registrar::Registrar::check_workspace [/t/fw]
";

    #[test]
    fn a_function_costs_the_calls_into_it_and_inlined_blocks_do_not_count_twice() {
        assert_eq!(calls_into(TREE, "Registrar::stage_front_end"), 41_765_319);
        assert_eq!(calls_into(TREE, "Registrar::check_workspace"), 1_240);
        assert_eq!(calls_into(TREE, "Registrar::stage_front"), 0);
        assert_eq!(calls_into(TREE, "Registrar::stage_matching"), 0);
    }
}
