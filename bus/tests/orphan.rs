//! A service whose creator died while creating it (its static config written,
//! nothing else) blocks every later open in the namespace; cleaning the
//! namespace once no node is alive removes it, and the service opens again.

use std::path::PathBuf;

use bus::Namespace;

fn service_configs(ns: &Namespace) -> Vec<PathBuf> {
    let prefix = ns.file_prefix();
    std::fs::read_dir("/tmp/iceoryx2/services")
        .map(|d| {
            d.flatten()
                .map(|e| e.path())
                .filter(|p| {
                    let name = p.file_name().unwrap().to_string_lossy().into_owned();
                    name.starts_with(&prefix) && name.ends_with(".service")
                })
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn an_orphaned_service_config_is_cleaned_when_no_node_is_alive() {
    let ns = Namespace::local(format!("orphan{}", std::process::id()));
    // A real service's static config, kept aside.
    let saved: Vec<(PathBuf, Vec<u8>)> = {
        let node = ns.create_node("maker").unwrap();
        let _outlet = bus::open::setpoint_outlet(&node, &ns).unwrap();
        let files = service_configs(&ns);
        assert!(!files.is_empty(), "no static config written");
        files
            .into_iter()
            .map(|p| {
                let bytes = std::fs::read(&p).unwrap();
                (p, bytes)
            })
            .collect()
    };
    assert!(
        service_configs(&ns).is_empty(),
        "dropping the service removes its config"
    );
    // As a creator killed mid-creation leaves it: the static config alone.
    for (p, bytes) in &saved {
        std::fs::write(p, bytes).unwrap();
    }
    {
        let node = ns.create_node("opener").unwrap();
        let err = bus::open::setpoint_inlet(&node, &ns)
            .err()
            .expect("the orphan blocks the open");
        assert!(err.to_string().contains("HangsInCreation"), "{err}");
    }
    let cleaned = ns.clean().unwrap();
    assert_eq!(cleaned.alive, 0);
    assert_eq!(cleaned.orphaned_services, saved.len());
    assert!(service_configs(&ns).is_empty());
    {
        let node = ns.create_node("opener").unwrap();
        assert!(
            bus::open::setpoint_inlet(&node, &ns).is_ok(),
            "opens after the clean"
        );
    }
    ns.clean().unwrap();
    assert!(service_configs(&ns).is_empty());
    let shm_left = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with(&ns.file_prefix())
        })
        .count();
    assert_eq!(shm_left, 0, "files of {ns} left in /dev/shm");
}
