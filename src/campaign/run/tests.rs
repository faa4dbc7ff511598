//! Unit tests of the campaign driver's checks and of pinning the config.

use super::*;

#[test]
fn policy_server_placeholders_must_come_in_pairs() {
    assert!(check_policy_server("reference", None).is_ok());
    assert!(check_policy_server("ws://127.0.0.1:{port}", Some("serve --port {port}")).is_ok());
    let e = check_policy_server("ws://127.0.0.1:{port}", None).unwrap_err();
    assert!(e.to_string().contains("only --policy-server-cmd"), "{e}");
    let e = check_policy_server("ws://127.0.0.1:8000", Some("serve --port {port}")).unwrap_err();
    assert!(e.to_string().contains("`{port}` placeholder"), "{e}");
    assert!(check_policy_server("ws://127.0.0.1:{port}", Some("serve")).is_err());
}

#[test]
fn the_scripted_expert_is_refused_and_a_server_address_is_kept() {
    let mut cfg = CampaignConfig::default();
    let pc = PolicyConfig::default();
    cfg.policy = "scripted".to_string();
    assert!(matches!(
        policy_driver(&cfg, &pc, false),
        Err(CampaignError::ScriptedPolicy)
    ));
    cfg.policy = "ws://127.0.0.1:{port}".to_string();
    assert_eq!(
        policy_driver(&cfg, &pc, true).unwrap(),
        Driver::Connect(cfg.policy.clone())
    );
}

#[test]
fn pinning_refuses_another_campaign_and_accepts_new_training_settings() {
    let dir = std::env::temp_dir().join(format!("safecast_pin_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut lines = Lines::default();
    let cfg = CampaignConfig::default();
    pin_config(&dir, &cfg, &mut lines).unwrap();
    pin_config(&dir, &cfg, &mut lines).unwrap();
    assert!(lines.0.is_empty(), "{:?}", lines.0);
    let mut seeds = cfg.clone();
    seeds.seeds = 3;
    pin_config(&dir, &seeds, &mut lines).unwrap();
    assert_eq!(lines.0.len(), 1, "{:?}", lines.0);
    let mut tasks = cfg.clone();
    tasks.tasks = "0".to_string();
    let e = pin_config(&dir, &tasks, &mut lines).unwrap_err();
    assert!(e.to_string().contains("differs in tasks"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Collects messages.
#[derive(Default)]
struct Lines(Vec<String>);

impl Reporter for Lines {
    fn message(&mut self, text: &str) {
        self.0.push(text.to_string());
    }
}
