//! Bad input: every class of mistake gets one clear error naming the node and the JSON
//! path (exit code 2), and no input makes the binary panic. Messages are asserted
//! exactly, so a changed message is a visible diff.

mod common;

use common::*;

/// Validates a graph text and returns (exit code, stderr).
fn check(text: &str, extra: &[&str]) -> (Option<i32>, String) {
    let dir = tempfile::tempdir().unwrap();
    write_graph(dir.path(), "g.json", text);
    let o = run(dir.path(), &args(&["eval", "g.json", "--no-cache"], extra));
    (o.status.code(), stderr(&o))
}

/// The smoke graph with one node replaced (or added).
fn smoke_with(id: &str, node: serde_json::Value) -> String {
    let mut g: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(repo().join("graphs/smoke.json")).unwrap()).unwrap();
    g["nodes"][id] = node;
    g.to_string()
}

fn assert_error(text: &str, extra: &[&str], expect: &str) {
    let (code, err) = check(text, extra);
    assert_eq!(code, Some(2), "{err}");
    assert_eq!(err.trim(), expect);
}

#[test]
fn bad_json_points_at_line_and_column() {
    assert_error(
        "{\n  \"format\": \"pvr-graph/1\",\n  \"nodes\": {\n    \"a\": {\"type\": \"Particles\",}\n  }\n}",
        &[],
        "error: line 4, column 31: JSON syntax error: trailing comma",
    );
}

#[test]
fn nan_is_refused_with_a_hint() {
    assert_error(
        r#"{"format": "pvr-graph/1", "nodes": {"key": {"type": "PointLight", "params": {"intensity": NaN}}}}"#,
        &[],
        "error: line 1, column 91: JSON syntax error: expected value (NaN and Infinity are not valid JSON numbers; values must be finite)",
    );
}

#[test]
fn infinite_values_via_set_are_refused() {
    assert_error(&smoke_with("key", serde_json::json!({"type": "PointLight"})), &["--set", "key.intensity=1e999"], "error: --set key.intensity=1e999: value is not valid JSON: number out of range (values must be finite numbers)");
}

#[test]
fn unknown_format_version_lists_supported_ones() {
    assert_error(
        r#"{"format": "pvr-graph/2", "nodes": {}}"#,
        &[],
        "error: format: unknown format version 'pvr-graph/2'; this build reads pvr-graph/1",
    );
}

#[test]
fn unknown_node_type_suggests_the_closest() {
    assert_error(
        &smoke_with("key", serde_json::json!({"type": "PointLigth"})),
        &[],
        "error: node 'key' at nodes.key.type: unknown node type 'PointLigth' (did you mean 'PointLight'?)",
    );
}

#[test]
fn unknown_param_suggests_the_closest() {
    assert_error(
        &smoke_with("density", serde_json::json!({"type": "Modeler", "inputs": {"primitives": ["puff"]}, "params": {"resolutoin": 200}})),
        &[],
        "error: node 'density' at nodes.density.params.resolutoin: unknown parameter 'resolutoin' for Modeler (did you mean 'resolution'?)",
    );
}

#[test]
fn wrong_param_type_names_the_type() {
    assert_error(
        &smoke_with("key", serde_json::json!({"type": "PointLight", "params": {"falloff": "yes"}})),
        &[],
        "error: node 'key' at nodes.key.params.falloff: expected a boolean (true/false or 0/1), got string \"yes\"",
    );
}

#[test]
fn out_of_range_value_gives_the_range() {
    assert_error(
        &smoke_with("camera", serde_json::json!({"type": "PerspectiveCamera", "params": {"fov": 200}})),
        &[],
        "error: node 'camera' at nodes.camera.params.fov: 200 is out of range [0.001, 179.999]",
    );
}

#[test]
fn missing_required_input_is_named() {
    assert_error(
        &smoke_with("smoke", serde_json::json!({"type": "VoxelVolume", "params": {"attributes": {"scattering": 4}}})),
        &[],
        "error: node 'smoke' at nodes.smoke.inputs.buffer: missing required input 'buffer' (VoxelBuffer)",
    );
}

#[test]
fn input_naming_a_missing_node_suggests_the_closest() {
    assert_error(&smoke_with("smoke", serde_json::json!({"type": "VoxelVolume", "inputs": {"buffer": "densty"}})), &[], "error: node 'smoke' at nodes.smoke.inputs.buffer: input names a missing node 'densty' (did you mean 'density'?)");
}

#[test]
fn wrong_port_type_names_both_types() {
    assert_error(
        &smoke_with("smoke", serde_json::json!({"type": "VoxelVolume", "inputs": {"buffer": "camera"}})),
        &[],
        "error: node 'smoke' at nodes.smoke.inputs.buffer: wrong port type: input 'buffer' takes VoxelBuffer, but 'camera' (PerspectiveCamera) gives Camera",
    );
}

#[test]
fn list_given_to_a_single_port_is_refused() {
    assert_error(&smoke_with("smoke", serde_json::json!({"type": "VoxelVolume", "inputs": {"buffer": ["density"]}})), &[], "error: node 'smoke' at nodes.smoke.inputs.buffer: input 'buffer' takes one VoxelBuffer (a node id), not a list");
}

#[test]
fn cycle_is_reported_with_its_path() {
    let g = r#"{"format": "pvr-graph/1", "nodes": {
        "a": {"type": "VoxelVolume", "inputs": {"buffer": "m"}},
        "m": {"type": "Modeler", "inputs": {"primitives": ["p"]}, "params": {"resolution": 8}},
        "p": {"type": "PyroclasticPoint", "inputs": {"geometry": "m"}}}}"#;
    let (code, err) = check(g, &[]);
    assert_eq!(code, Some(2));
    assert!(err.contains("wrong port type") || err.contains("cycle"), "{err}");
    let g = r#"{"format": "pvr-graph/1", "nodes": {
        "r": {"type": "Render", "inputs": {"camera": "c", "volume": "v", "lights": ["o"]}},
        "c": {"type": "PerspectiveCamera"},
        "v": {"type": "VoxelVolume", "inputs": {"buffer": "b"}},
        "b": {"type": "ReadVoxelBuffer", "params": {"path": "g.json"}},
        "o": {"type": "OtfTransmittanceMapOccluder", "inputs": {"light": "o2", "volume": "v"}},
        "o2": {"type": "OtfTransmittanceMapOccluder", "inputs": {"light": "o", "volume": "v"}}}}"#;
    assert_error(g, &[], "error: node 'o' at nodes.o.inputs: cycle: o -> o2 -> o");
}

#[test]
fn missing_file_is_named() {
    let g = r#"{"format": "pvr-graph/1", "nodes": {"b": {"type": "ReadVoxelBuffer", "params": {"path": "nowhere.pvrvox"}}}}"#;
    let (code, err) = check(g, &[]);
    assert_eq!(code, Some(2));
    assert!(
        err.starts_with("error: node 'b' at nodes.b.params.path: file not found: ")
            && err.trim_end().ends_with("nowhere.pvrvox"),
        "{err}"
    );
}

#[test]
fn resolution_beyond_the_memory_limit_is_refused_before_allocating() {
    assert_error(
        &std::fs::read_to_string(repo().join("graphs/smoke.json")).unwrap(),
        &["--set", "density.resolution=[2000,2000,2000]", "--memory-limit", "1G"],
        "error: node 'density' at nodes.density.params.resolution: a 2000x2000x2000 buffer needs 96000.0 MB, more than --memory-limit 1073.7 MB; lower the resolution or raise the limit",
    );
}

#[test]
fn two_writers_of_one_file_are_refused_unless_only_one_is_evaluated() {
    let g = std::fs::read_to_string(repo().join("graphs/smoke.json")).unwrap();
    let (code, err) = check(&g, &["--set", "png.path=\"out/./smoke.exr\""]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.starts_with("error: node 'png' at nodes.png.params.path: node 'exr' writes ")
            && err.contains("out/smoke.exr too; two writers of one file would leave whichever finished last"),
        "{err}"
    );
    let small = ["--set", "density.resolution=20", "--set", "camera.resolution=[32,24]"];
    let (code, err) = check(&g, &args(&["--set", "png.path=\"out/smoke.exr\"", "--node", "exr"], &small));
    assert_eq!(code, Some(0), "{err}");
}

#[test]
fn a_node_may_not_read_a_file_that_the_same_evaluation_writes() {
    let dir = tempfile::tempdir().unwrap();
    let g = r#"{"format": "pvr-graph/1", "nodes": {
        "pts": {"type": "Particles", "params": {"points": {"P": [[0, 0, 0]]}}},
        "puff": {"type": "PyroclasticPoint", "inputs": {"geometry": "pts"}},
        "density": {"type": "Modeler", "inputs": {"primitives": ["puff"]}, "params": {"resolution": 16}},
        "save": {"type": "WriteVoxelBuffer", "inputs": {"buffer": "density"}, "params": {"path": "d.pvrvox"}},
        "load": {"type": "ReadVoxelBuffer", "params": {"path": "d.pvrvox"}},
        "copy": {"type": "WriteVoxelBuffer", "inputs": {"buffer": "load"}, "params": {"path": "e.pvrvox"}}}}"#;
    write_graph(dir.path(), "g.json", g);
    // The file must be there to validate the reader: written first by the writer alone.
    let mut first: serde_json::Value = serde_json::from_str(g).unwrap();
    for id in ["load", "copy"] {
        first["nodes"].as_object_mut().unwrap().remove(id);
    }
    write_graph(dir.path(), "first.json", &first.to_string());
    let o = run(dir.path(), &["eval", "first.json", "--no-cache"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(dir.path(), &["eval", "g.json", "--no-cache"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.starts_with("error: node 'load' at nodes.load.params.path: node 'save' writes ")
            && err.contains("d.pvrvox in this evaluation; read it in a later one (or evaluate --node save first)"),
        "{err}"
    );
    // One at a time, as the message says.
    let o = run(dir.path(), &["eval", "g.json", "--no-cache", "--node", "copy"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_graph_without_sinks_says_there_is_nothing_to_evaluate() {
    let (code, err) = check(r#"{"format": "pvr-graph/1", "nodes": {"cam": {"type": "PerspectiveCamera"}}}"#, &[]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.starts_with("warning: nothing to evaluate: the graph has no sinks"), "{err}");
    let (code, err) =
        check(r#"{"format": "pvr-graph/1", "nodes": {"cam": {"type": "PerspectiveCamera"}}}"#, &["--node", "cam"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(!err.contains("nothing to evaluate"), "{err}");
}

#[test]
fn a_node_id_written_twice_is_an_error_not_a_lost_node() {
    assert_error(
        "{\n \"format\": \"pvr-graph/1\",\n \"nodes\": {\n  \"cam\": {\"type\": \"PerspectiveCamera\"},\n  \"cam\": {\"type\": \"PointLight\"}\n }\n}",
        &[],
        "error: line 5, column 7: JSON syntax error: duplicate key 'cam'",
    );
}

#[test]
fn a_memory_limit_under_a_tenth_of_a_megabyte_is_said_in_bytes() {
    let (code, err) =
        check(&std::fs::read_to_string(repo().join("graphs/smoke.json")).unwrap(), &["--memory-limit", "1K"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("a 200x200x200 buffer needs 96.0 MB, more than --memory-limit 1024 bytes;"), "{err}");
}

#[test]
fn a_thread_count_past_1024_is_refused_before_any_thread_starts() {
    let (code, err) =
        check(&std::fs::read_to_string(repo().join("graphs/smoke.json")).unwrap(), &["--threads", "100000"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("invalid value '100000' for '--threads <THREADS>'") && err.contains("0..=1024"), "{err}");
}

#[test]
fn int_resolution_beyond_the_memory_limit_fails_before_allocating() {
    let (code, err) = check(
        &std::fs::read_to_string(repo().join("graphs/smoke.json")).unwrap(),
        &["--set", "density.resolution=3000", "--memory-limit", "1G"],
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("node 'density' (Modeler) failed: nodes.density.params.resolution: a 2999x2999x2999 buffer needs"),
        "{err}"
    );
}

#[test]
fn unwritable_output_path_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    write_graph(dir.path(), "blocker", "a file, not a folder");
    let g = smoke_with(
        "png",
        serde_json::json!({"type": "WriteImage", "inputs": {"image": "beauty"}, "params": {"path": "blocker/smoke.png"}}),
    );
    write_graph(dir.path(), "g.json", &g);
    let o = run(dir.path(), &["eval", "g.json", "--no-cache"]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.starts_with("error: node 'png' at nodes.png.params.path: cannot write ")
            && err.contains("blocker is not a folder"),
        "{err}"
    );
    assert!(!dir.path().join("out").exists(), "nothing was written");
}

#[test]
fn wrong_output_extension_is_refused() {
    assert_error(
        &smoke_with(
            "png",
            serde_json::json!({"type": "WriteImage", "inputs": {"image": "beauty"}, "params": {"path": "out/smoke.tiff"}}),
        ),
        &[],
        "error: node 'png' at nodes.png.params.path: cannot write 'out/smoke.tiff': the extension must be .exr or .png",
    );
}

#[test]
fn unknown_global_and_bad_shutter() {
    assert_error(r#"{"format": "pvr-graph/1", "globals": {"shuter": 0.5, "fps": 0}, "nodes": {}}"#, &[], "error: globals.shuter: unknown global 'shuter' (did you mean 'shutter'?)\nerror: globals.fps: fps must be a number > 0");
}

#[test]
fn set_on_a_missing_node_suggests_the_closest() {
    assert_error(
        &std::fs::read_to_string(repo().join("graphs/smoke.json")).unwrap(),
        &["--set", "densty.resolution=10"],
        "error: --set densty.resolution=10: no node 'densty' (did you mean 'density'?)",
    );
}

#[test]
fn no_input_makes_the_binary_panic() {
    let smoke = std::fs::read_to_string(repo().join("graphs/smoke.json")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let bytes = smoke.as_bytes();
    let mut cases: Vec<String> =
        (0..bytes.len()).step_by(37).map(|i| String::from_utf8_lossy(&bytes[..i]).into_owned()).collect();
    for (from, to) in [
        ("200", "-1"),
        ("320, 240", "0, 0"),
        ("\"Modeler\"", "\"Render\""),
        ("[4, 6, 8]", "[\"x\"]"),
        ("\"points\"", "\"puff\""),
        ("1.5", "{}"),
        ("[10, 10, 10]", "null"),
        ("\"samples\": 8", "\"samples\": 1"),
    ] {
        cases.push(smoke.replacen(from, to, 1));
    }
    for (i, c) in cases.iter().enumerate() {
        write_graph(dir.path(), "g.json", c);
        let o = run(dir.path(), &["validate", "g.json"]);
        let code = o.status.code();
        assert!(matches!(code, Some(0) | Some(2)), "case {i} exited {code:?}: {}\n{c}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"), "case {i}: {}", stderr(&o));
    }
}
