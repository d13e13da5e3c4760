//! `hipponav export pynn` writes a valid Python script of the exact network.
use std::process::Command;

#[test]
fn export_pynn_compiles_and_describes_the_network() {
    let hipponav = system_tests::bin("hipponav");
    assert!(
        hipponav.exists(),
        "{} missing: run `cargo build -p hipponav` first",
        hipponav.display()
    );
    let dir = tempfile::tempdir().unwrap();
    for (world, w, h, b) in [("test4x4simple", 4, 4, 5), ("test6x6simple", 6, 6, 6)] {
        let script = dir.path().join(format!("{world}.py"));
        let wf = system_tests::repo_root().join(format!("launch/worlds/{world}.toml"));
        let st = Command::new(&hipponav)
            .args(["export", "pynn", "--world"])
            .arg(&wf)
            .arg("--out")
            .arg(&script)
            .status()
            .unwrap();
        assert!(st.success());
        let text = std::fs::read_to_string(&script).unwrap();
        for needle in [
            "INJECT_KEY = 0x70000",
            "SpikeInjector",
            "activate_live_output_for",
            "STDPMechanism",
            "SpikePairRule",
            "AdditiveWeightDependence",
        ] {
            assert!(text.contains(needle), "{world}: script lacks {needle}");
        }
        if Command::new("python3").arg("--version").output().is_err() {
            system_tests::skip_missing("python3", "apt-get install python3");
            return;
        }
        let c = Command::new("python3")
            .args(["-m", "py_compile"])
            .arg(&script)
            .status()
            .unwrap();
        assert!(c.success(), "{world}: py_compile failed");
        let out = Command::new("python3")
            .arg(&script)
            .arg("--describe")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let d: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let nc = w * h;
        assert_eq!(d["cue_bits"], b);
        assert_eq!(d["populations"]["IL"], b + 9);
        assert_eq!(d["populations"]["OL"], b + 8);
        assert_eq!(d["populations"]["CA3cue"], nc);
        assert_eq!(d["populations"]["DG"], nc);
        assert_eq!(d["populations"]["PPC_out"], 4);
        // 1 + 1 const, B NOT, 2·NC AND/OR, NC CA3cue, 8 CA3cont, B CA1, B+8 OL, 1+4+4+1+4 PPC.
        assert_eq!(
            d["neurons"],
            (b + 9) + 2 + b + 2 * nc + nc + 8 + b + (b + 8) + 14
        );
    }
}
