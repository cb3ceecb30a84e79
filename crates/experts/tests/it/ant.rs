//! The ant mazes' expert: a missing or foreign walker is refused with what to do.

use funnel_envs::load_shipped;
use funnel_experts::ExpertError;
use funnel_experts::ant::{AntMazeExpert, default_walker};

fn chain(e: &ExpertError) -> String {
    let mut out = e.to_string();
    let mut s = std::error::Error::source(e);
    while let Some(inner) = s {
        out.push_str(": ");
        out.push_str(&inner.to_string());
        s = inner.source();
    }
    out
}

#[test]
fn a_missing_or_foreign_walker_is_refused() {
    let world = load_shipped("ant-umaze").expect("ant maze");
    let dir = tempfile::tempdir().expect("tempdir");
    let missing = dir.path().join("policy.safetensors");
    let Err(e) = AntMazeExpert::load(world.as_ref(), &missing) else {
        panic!("no walker file")
    };
    let text = chain(&e);
    assert!(
        text.contains(&missing.display().to_string())
            && text.contains("just rl-train ant-arena-ppo"),
        "{text}"
    );
    let hopper = funnel_core::paths::experts_dir()
        .join("hopper")
        .join("policy.safetensors");
    let Err(e) = AntMazeExpert::load(world.as_ref(), &hopper) else {
        panic!("a hopper is no walker")
    };
    let text = chain(&e);
    assert!(
        text.contains("'hopper'") && text.contains("not an ant arena"),
        "{text}"
    );
    assert!(default_walker().ends_with("ant-locomotion/policy.safetensors"));
}
