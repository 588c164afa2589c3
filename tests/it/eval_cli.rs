//! `salm eval` and `salm sim` as a user runs them: the real binary, real files.

use std::process::Command;

fn salm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_salm"))
}

fn eval_json(dir: &std::path::Path, name: &str, extra: &[&str]) -> serde_json::Value {
    let out = dir.join(name);
    let status = salm()
        .args(["eval", "--method", "orca", "--episodes", "6", "--seed", "4", "--json"])
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let stdout = String::from_utf8_lossy(&status.stdout);
    assert!(stdout.contains("SR") && stdout.contains("orca"), "table printed: {stdout}");
    serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
}

fn without_timing(mut v: serde_json::Value) -> serde_json::Value {
    let o = v.as_object_mut().unwrap();
    o.remove("steps_per_s");
    o.remove("wall_s");
    v
}

#[test]
fn the_same_seed_gives_identical_json_apart_from_timing() {
    let dir = tempfile::tempdir().unwrap();
    let a = eval_json(dir.path(), "a.json", &[]);
    let b = eval_json(dir.path(), "b.json", &[]);
    for key in [
        "method",
        "task",
        "episodes",
        "seed",
        "sr",
        "collision_rate",
        "timeout_rate",
        "lost_rate",
        "mean_time_s",
        "path_length_m",
        "intrusion_ratio",
        "min_separation_m",
        "compliance",
        "jerk",
        "ss",
        "steps_per_s",
        "per_episode",
    ] {
        assert!(a.get(key).is_some(), "report lacks {key}");
    }
    assert_eq!(a["per_episode"].as_array().unwrap().len(), 6);
    assert_eq!(without_timing(a), without_timing(b));
}

#[test]
fn human_following_runs_and_rates_are_fractions() {
    let dir = tempfile::tempdir().unwrap();
    let r = eval_json(dir.path(), "hf.json", &["--task", "hf"]);
    assert_eq!(r["task"], "hf");
    let sum: f64 = ["sr", "collision_rate", "timeout_rate", "lost_rate", "error_rate"]
        .iter()
        .map(|k| r[*k].as_f64().unwrap())
        .sum();
    assert!((sum - 1.0).abs() < 1e-9, "outcome rates add up to 1: {sum}");
    let ss = r["ss"].as_f64().unwrap();
    assert!((0.0..=100.0).contains(&ss));
}

#[test]
fn render_writes_one_svg_per_episode() {
    let dir = tempfile::tempdir().unwrap();
    let render = dir.path().join("svg");
    let status = salm()
        .args(["eval", "--method", "social-force", "--episodes", "3", "--render"])
        .arg(&render)
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let files: Vec<_> = std::fs::read_dir(&render).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 3);
    let svg = std::fs::read_to_string(&files[0]).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("polyline"));
}

#[test]
fn render_animate_writes_one_parseable_replay_per_episode() {
    let dir = tempfile::tempdir().unwrap();
    let render = dir.path().join("replays");
    let status = salm()
        .args(["eval", "--method", "orca", "--task", "hf", "--episodes", "2", "--render"])
        .arg(&render)
        .arg("--animate")
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let mut files: Vec<_> = std::fs::read_dir(&render).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    let names: Vec<_> = files.iter().map(|f| f.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["orca_hf_seed0.svg", "orca_hf_seed1.svg"]);
    for file in files {
        let svg = std::fs::read_to_string(&file).unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        assert_eq!(doc.root_element().tag_name().name(), "svg");
        let moving = doc.descendants().filter(|n| n.has_tag_name("animateTransform")).count();
        assert!(moving >= 2, "{}: the robot and the user move ({moving} animated agents)", file.display());
    }
}

#[test]
fn animate_without_render_is_refused_naming_the_flag() {
    let out = salm().args(["eval", "--episodes", "1", "--animate"]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--render"), "{err}");
}

#[test]
fn a_bad_scenario_key_is_named_with_its_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[crowd]\nkind = 'circle_crossing'\nhumans = 4\nradius = 5\nspeed = 3\n").unwrap();
    let out = salm().args(["eval", "--episodes", "1", "--scenario"]).arg(&path).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml") && err.contains("speed"), "{err}");
}

#[test]
fn sim_writes_the_csv_with_the_initial_state_first() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("traj.csv");
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/corridor_explicit.toml");
    let status =
        salm().args(["sim", "--scenario", scenario, "--steps", "40", "--out"]).arg(&out).output().unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let csv = std::fs::read_to_string(&out).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("step,t,agent,kind,px,py,vx,vy"));
    let first: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(&first[..4], &["0", "0.0000", "0", "human"]);
    assert_eq!(first[4].parse::<f64>().unwrap(), -3.0, "human 0 starts where the file says");
    // 5 humans (the last one the user) for 41 states.
    assert_eq!(csv.lines().count(), 1 + 5 * 41);
    assert!(csv.contains(",4,user,"));
}

#[test]
fn sim_with_a_method_includes_the_robot() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("traj.csv");
    let status =
        salm().args(["sim", "--method", "orca", "--steps", "20", "--out"]).arg(&out).output().unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let csv = std::fs::read_to_string(&out).unwrap();
    assert!(csv.lines().nth(1).unwrap().starts_with("0,0.0000,-1,robot,"));
    let summary = String::from_utf8_lossy(&status.stdout);
    assert!(
        summary.starts_with("sim: wrote ")
            && summary.contains(&format!(" steps of orca on p2p to {} (", out.display()))
            && summary.contains(" at t="),
        "one line says what was written where and how the episode ended: {summary}"
    );
}

#[test]
fn sim_without_a_method_says_what_it_wrote() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("humans.csv");
    let status = salm().args(["sim", "--steps", "7", "--out"]).arg(&out).output().unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    assert_eq!(
        String::from_utf8_lossy(&status.stdout),
        format!("sim: wrote 7 steps of the humans alone to {}\n", out.display())
    );
}

/// The ONNX Runtime library this test run uses: `ORT_DYLIB_PATH` (scripts/test sets it), else the
/// wheel scripts/ort-lib installed in this checkout.
fn runtime_library() -> std::path::PathBuf {
    std::env::var_os("ORT_DYLIB_PATH")
        .map(std::path::PathBuf::from)
        .or_else(|| salm::onnx::venv_library(std::path::Path::new(env!("CARGO_MANIFEST_DIR"))))
        .expect("an ONNX Runtime library: run scripts/ort-lib or set ORT_DYLIB_PATH")
}

/// `salm` started in `dir`, with no model path or runtime named by the environment.
fn salm_in(dir: &std::path::Path) -> Command {
    let mut cmd = salm();
    cmd.current_dir(dir);
    for var in ["ORT_DYLIB_PATH", "SALM_ORT_LIBRARY", "SALM_RLNM_MODEL", "SALM_NAVISTAR_MODEL"] {
        cmd.env_remove(var);
    }
    cmd
}

#[test]
fn run_from_another_folder_salm_finds_the_committed_model_and_the_wheel_scripts_ort_lib_installs() {
    // A folder laid out as scripts/ort-lib leaves a checkout, without the models: the wheel is found
    // from the working directory, the model from the checkout the binary was built in.
    let dir = tempfile::tempdir().unwrap();
    let capi = dir.path().join("target/ort-venv/lib/python3.12/site-packages/onnxruntime/capi");
    std::fs::create_dir_all(&capi).unwrap();
    std::os::unix::fs::symlink(runtime_library(), capi.join("libonnxruntime.so.1.31.1")).unwrap();
    let out = salm_in(dir.path())
        .args(["eval", "--method", "sa-rlnm", "--episodes", "1", "--humans", "2"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("sa-rlnm"));
}

#[test]
fn a_method_whose_runtime_cannot_load_says_which_method_and_what_to_run() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("libonnxruntime.so.1.31.1");
    let eval = salm_in(dir.path())
        .args(["eval", "--method", "sa-rlnm", "--episodes", "1", "--ort-library"])
        .arg(&missing)
        .output()
        .unwrap();
    assert!(!eval.status.success());
    let err = String::from_utf8_lossy(&eval.stderr);
    assert!(err.contains("cannot run sa-rlnm") && err.contains("scripts/ort-lib"), "{err}");

    let table = salm_in(dir.path())
        .args(["table", "--episodes", "1", "--humans", "2", "--ort-library"])
        .arg(&missing)
        .output()
        .unwrap();
    assert!(table.status.success(), "{}", String::from_utf8_lossy(&table.stderr));
    let err = String::from_utf8_lossy(&table.stderr);
    let skipped: Vec<&str> = err.lines().filter(|l| l.starts_with("table: not running")).collect();
    assert_eq!(skipped.len(), 1, "one line per reason: {err}");
    assert!(skipped[0].contains("salm") && skipped[0].contains("scripts/ort-lib"), "{err}");
    assert!(!err.contains("logs why"), "{err}");
    let rows = String::from_utf8_lossy(&table.stdout);
    assert!(
        rows.contains("| ORCA | ") && rows.contains("| SALM (not run) |"),
        "the baselines still run: {rows}"
    );
}

#[test]
fn sim_judged_writes_one_judged_row_per_step_taken() {
    let dir = tempfile::tempdir().unwrap();
    let (out, judged) = (dir.path().join("traj.csv"), dir.path().join("judged.csv"));
    let status = salm()
        .args(["sim", "--method", "orca", "--task", "hf", "--seed", "3", "--steps", "30", "--out"])
        .arg(&out)
        .arg("--judged")
        .arg(&judged)
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    let agents = std::fs::read_to_string(&out).unwrap();
    let states = agents.lines().skip(1).filter(|l| l.split(',').nth(3) == Some("robot")).count();
    let judged = std::fs::read_to_string(&judged).unwrap();
    let mut lines = judged.lines();
    assert_eq!(
        lines.next(),
        Some(
            "step,t,social_distance_m,max_speed,follow_distance_m,after_feedback,follow_required,\
             min_gap_pedestrians,intrusion,distance,speed,norm,follow"
        )
    );
    let rows: Vec<Vec<String>> = lines.map(|l| l.split(',').map(str::to_string).collect()).collect();
    assert_eq!(rows.len(), states - 1, "one row per step after the initial state");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[0], (i + 1).to_string());
        let (sd, gap): (f64, f64) = (r[2].parse().unwrap(), r[7].parse().unwrap());
        // The distance rule and the intrusion flag are the same judgement, seen from two sides.
        assert_eq!(r[9] == "1", gap >= sd, "{r:?}");
        assert_eq!(r[8] == "1", gap < sd, "{r:?}");
    }

    let alone =
        salm().args(["sim", "--steps", "5", "--out"]).arg(&out).args(["--judged", "x.csv"]).output().unwrap();
    assert!(!alone.status.success());
    assert!(String::from_utf8_lossy(&alone.stderr).contains("--method"));
}

#[test]
fn table_writes_the_grid_as_json_markdown_and_a_chart() {
    let dir = tempfile::tempdir().unwrap();
    let (json, md, svg) = (dir.path().join("t.json"), dir.path().join("t.md"), dir.path().join("t.svg"));
    let out = salm()
        .args(["table", "--episodes", "2", "--methods", "orca,linear", "--json"])
        .arg(&json)
        .arg("--markdown")
        .arg(&md)
        .arg("--plot")
        .arg(&svg)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let t: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(t["scenario"], "navistar", "Table 1 runs in the paper's setting by default");
    assert_eq!((t["episodes"].as_u64(), t["seed"].as_u64()), (Some(2), Some(0)));
    assert_eq!((t["llm"].as_str(), t["mode"].as_str()), (Some("offline"), Some("lockstep")));
    let rows = t["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for row in rows {
        for task in ["p2p", "hf"] {
            let sr = row[task]["sr"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&sr));
            assert!((0.0..=100.0).contains(&row[task]["ss"].as_f64().unwrap()));
        }
        let avg = (row["p2p"]["sr"].as_f64().unwrap() + row["hf"]["sr"].as_f64().unwrap()) / 2.0;
        assert!((row["avg"]["sr"].as_f64().unwrap() - avg).abs() < 1e-12);
        for cell in [&row["p2p"], &row["hf"], &row["avg"]] {
            let ci = |key: &str| [cell[key][0].as_f64().unwrap(), cell[key][1].as_f64().unwrap()];
            let (sr, [lo, hi]) = (cell["sr"].as_f64().unwrap(), ci("sr_ci"));
            assert!(lo <= sr && sr <= hi && lo >= 0.0 && hi <= 1.0, "sr {sr} in {lo}..{hi}");
            let (ss, [lo, hi]) = (cell["ss"].as_f64().unwrap(), ci("ss_ci"));
            assert!(lo <= ss + 1e-9 && ss <= hi + 1e-9, "ss {ss} in {lo}..{hi}");
        }
    }
    assert_eq!(rows[0]["paper"]["sr"][0], 42.0, "ORCA carries the paper's figures");
    let markdown = std::fs::read_to_string(&md).unwrap();
    assert!(markdown.contains("| ORCA | ") && markdown.contains("[42]"), "{markdown}");
    assert!(markdown.contains("Scenario: navistar") && markdown.contains("95 % intervals"), "{markdown}");
    assert!(std::fs::read_to_string(&svg).unwrap().starts_with("<svg"));
}

/// The fidelity check: on CrowdNav's default test setting our `orca` is CrowdNav's ORCA robot, whose
/// published figures are success 0.43, collision 0.57, 10.86 s (Chen et al., ICRA 2019, Table I).
/// 200 episodes give a standard error of about 0.035, so the band below holds a faithful ORCA with
/// room to spare and can never hold the preference-aware `orca-social` (success about 0.9 there).
#[test]
fn orca_on_crowdnavs_setting_lands_on_crowdnavs_published_row() {
    let dir = tempfile::tempdir().unwrap();
    let run = |method: &str| -> serde_json::Value {
        let out = dir.path().join(format!("{method}.json"));
        let status = salm()
            .args(["eval", "--method", method, "--task", "p2p", "--episodes", "200", "--seed", "1000"])
            .args(["--scenario", concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/crowdnav.toml"), "--json"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
        serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
    };
    let orca = run("orca");
    assert_eq!(orca["scenario"], "crowdnav");
    let (sr, collision) = (orca["sr"].as_f64().unwrap(), orca["collision_rate"].as_f64().unwrap());
    let time = orca["mean_time_s"].as_f64().unwrap();
    assert!((0.33..=0.53).contains(&sr), "success {sr} (CrowdNav: 0.43)");
    assert!((0.47..=0.67).contains(&collision), "collision {collision} (CrowdNav: 0.57)");
    assert!((time - 10.86).abs() < 1.0, "navigation time {time} s (CrowdNav: 10.86 s)");
    let social = run("orca-social");
    assert!(social["sr"].as_f64().unwrap() > 0.7, "the preference-aware ORCA is another robot: {social}");
}

#[test]
fn a_unicycle_robot_runs_in_eval_and_table_and_a_holonomic_policy_is_refused_with_its_reason() {
    let dir = tempfile::tempdir().unwrap();
    let unicycle = eval_json(dir.path(), "u.json", &["--kinematics", "unicycle"]);
    let holonomic = eval_json(dir.path(), "h.json", &[]);
    assert_eq!(unicycle["per_episode"].as_array().unwrap().len(), 6);
    assert_ne!(
        unicycle["per_episode"], holonomic["per_episode"],
        "the same scenes driven as a unicycle are other episodes"
    );
    let refused = salm()
        .args(["eval", "--method", "cadrl", "--kinematics", "unicycle", "--episodes", "1"])
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("cadrl") && err.contains("holonomic"), "{err}");

    let json = dir.path().join("t.json");
    let table = salm()
        .args([
            "table",
            "--episodes",
            "1",
            "--humans",
            "2",
            "--kinematics",
            "unicycle",
            "--methods",
            "orca,linear",
        ])
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(table.status.success(), "{}", String::from_utf8_lossy(&table.stderr));
    assert!(String::from_utf8_lossy(&table.stdout).contains("unicycle robot"));
    let t: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    assert_eq!(t["kinematics"], "unicycle");
    assert_eq!(t["rows"].as_array().unwrap().len(), 2);
}
