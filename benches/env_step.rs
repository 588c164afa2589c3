//! Simulator throughput: env steps per second on the default scenario (10 humans + 1 user, circle
//! crossing, ORCA humans), one thread, the robot driven by the `linear` baseline so the figure is the
//! simulator's own cost. Episodes that end are replaced by the next seed, as a training loop would.
//!
//! Run: `cargo bench --bench env_step` (criterion prints time per 1,000 steps and steps/s).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use crowdsim::env::Env;
use crowdsim::scenario::Scenario;
use crowdsim::{Task, baselines};

const STEPS: u64 = 1_000;

fn env_steps(c: &mut Criterion) {
    let scenario = Scenario::default_circle();
    let mut group = c.benchmark_group("env_step");
    group.throughput(Throughput::Elements(STEPS));
    for task in [Task::P2p, Task::Hf] {
        group.bench_function(format!("default_scenario_{task}"), |b| {
            let mut seed = 0;
            let mut policy = baselines::by_name("linear", scenario.time_step).unwrap();
            let new_env = |seed: u64| {
                let mut env = Env::new(&scenario, task, seed).unwrap();
                env.set_recording(false);
                env
            };
            let mut env = new_env(seed);
            b.iter(|| {
                for _ in 0..STEPS {
                    let obs = env.observation();
                    let guidance = env.truth().clone();
                    let v = policy.act(&obs, &guidance);
                    if env.step(v).done.is_some() {
                        seed += 1;
                        env = new_env(seed);
                    }
                }
            });
        });
    }
    group.finish();
}

criterion_group!(benches, env_steps);
criterion_main!(benches);
