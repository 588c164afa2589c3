//! The memory mechanism end to end: `salm demos record` fills the demonstrations table from
//! successful episodes; a navigator's T_H starts from the nearest demonstrations and is replaced by
//! the episode's own executed history as it accumulates.

use std::sync::{Arc, Mutex};

use crowdsim::{Guidance, HumanState, Observation, RobotState, Task, baselines, guidance::Point};
use salm::control::Mode;
use salm::lnm::{Lnm, LnmError, LnmInput, LnmOutput};

use crate::support::scripted_lnm;
use salm::control::{Method, Navigator};
use salm::memory::Store;
use salm::memory::demos::DemoBank;
use salm::navigator::language::{Fusion, LanguageNavigator, RlSource};
use salm::navigator::{LanguageBlocks, NavigatorConfig};

/// Keeps every T_H it is given and walks north.
struct RecordingLnm(Mutex<Vec<String>>);

#[async_trait::async_trait]
impl Lnm for RecordingLnm {
    fn name(&self) -> String {
        "recording".into()
    }
    async fn act(&self, input: &LnmInput) -> Result<LnmOutput, LnmError> {
        self.0.lock().unwrap().push(input.memory.clone());
        Ok(scripted_lnm::output(&self.name(), [0.0, 0.5], 0.0))
    }
}

fn record_demos(db: &std::path::Path) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_salm"))
        .args(["demos", "record", "--method", "orca", "--episodes", "3", "--task", "p2p", "--db"])
        .arg(db)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("recorded"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn t_h_starts_from_demonstrations_and_is_replaced_by_own_history() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("demos.db");
    let path = db.clone();
    tokio::task::spawn_blocking(move || record_demos(&path)).await.unwrap();
    let store = Store::open(&db).await.unwrap();
    let demos = store.demonstrations(u32::MAX).await.unwrap();
    store.close().await;
    assert!(!demos.is_empty(), "successful orca episodes left demonstrations");
    assert!(demos.iter().all(|d| d.method == Method::Orca && d.situation.task == Task::P2p));

    let lnm = Arc::new(RecordingLnm(Mutex::new(Vec::new())));
    let cfg = NavigatorConfig {
        mode: Mode::Lockstep,
        demos: Some(Arc::new(DemoBank::new(demos))),
        ..NavigatorConfig::default()
    };
    let mut nav = LanguageNavigator::new(
        Method::SaLfm,
        Fusion::Fixed,
        baselines::by_name("linear", 0.25).map(|p| Box::new(p) as Box<dyn RlSource>),
        LanguageBlocks { lnm: lnm.clone(), ..LanguageBlocks::offline(0.25) },
        cfg,
    );
    let mut g = Guidance::default_for(Task::P2p);
    g.goal = Some(Point::new(0.0, 5.0));
    for k in 0..8 {
        let obs = Observation {
            t: k as f64 * 0.25,
            robot: RobotState { px: 0.0, py: k as f64 * 0.1, vx: 0.0, vy: 0.4, radius: 0.3, theta: None },
            humans: vec![HumanState { id: 1, px: 1.0, py: 2.0, vx: 0.0, vy: 0.0, radius: 0.3 }],
            user_id: None,
        };
        nav.decide(&obs, &g).await;
    }
    let seen = lnm.0.lock().unwrap().clone();
    assert!(seen[0].contains("demo (orca)"), "first T_H: {}", seen[0]);
    assert!(!seen[0].contains("executed"), "no own history yet");
    assert!(seen[2].contains("demo (orca)") && seen[2].contains("executed"));
    assert!(!seen[7].contains("demo ("), "demonstrations replaced: {}", seen[7]);
    assert!(
        seen[7].starts_with("executed in the last 5 ticks"),
        "the last five executed actions: {}",
        seen[7]
    );
    assert_eq!(seen[7].matches(") (").count(), 4, "{}", seen[7]);
}
