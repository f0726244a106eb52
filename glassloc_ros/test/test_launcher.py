"""glassloc_launch's launch files: both accepted forms, and a one-line message with exit code 2 for bad ones."""

from __future__ import annotations

import os
import stat

import pytest

from glassloc_ros.launcher import LaunchFileError, launch_main, load_launch_file

NODE = "  - package: glassloc_ros\n    executable: lightfield_player\n    params_files: [player.yaml]\n"


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "player.yaml").write_text("lightfield_player:\n  ros__parameters:\n    loop: false\n")
    return tmp_path


def test_a_top_level_list_and_a_nodes_key_give_the_same_entries(folder):
    (folder / "list.yaml").write_text(NODE)
    (folder / "mapping.yaml").write_text("nodes:\n" + NODE)
    as_list = load_launch_file(folder / "list.yaml")
    assert as_list == load_launch_file(folder / "mapping.yaml")
    assert as_list == [
        {
            "package": "glassloc_ros",
            "executable": "lightfield_player",
            "name": None,
            "params_files": [str((folder / "player.yaml").resolve())],
            "params": {},
            "remappings": {},
            "args": [],
        }
    ]


def test_optional_keys_are_kept(folder):
    (folder / "full.yaml").write_text(
        "- package: glassloc_sim\n  executable: lytro_emulator\n  name: camera\n"
        "  args: [--port, 5678, --spp, 8]\n  params: {use_sim_time: true}\n  remappings: {/a: /b}\n"
    )
    (entry,) = load_launch_file(folder / "full.yaml")
    assert entry["name"] == "camera" and entry["args"] == ["--port", "5678", "--spp", "8"]
    assert entry["params"] == {"use_sim_time": True} and entry["remappings"] == {"/a": "/b"}


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("nodes: [\n", "not valid YAML at line"),
        ("", "expected a non-empty list of nodes"),
        ("nodes: []\n", "expected a non-empty list of nodes"),
        ("just a string\n", "got a str"),
        ("nodes:\n" + NODE + "extra: 1\n", "unknown top-level key(s) ['extra']"),
        ("- lightfield_player\n", "node #0: expected a mapping"),
        ("- package: glassloc_ros\n", "node #0: missing 'executable'"),
        ("- {package: glassloc_ros, executable: 3}\n", "'executable' must be a non-empty string"),
        ("- {package: glassloc_ros, executable: x, param_files: [a.yaml]}\n", "unknown key(s) ['param_files']"),
        ("- {package: glassloc_ros, executable: x, params_files: a.yaml}\n", "'params_files' must be a list"),
        ("- {package: glassloc_ros, executable: x, params_files: [missing.yaml]}\n", "'missing.yaml' not found"),
        ("- {package: glassloc_ros, executable: x, params: [1, 2]}\n", "'params' must be a mapping"),
        ("- {package: glassloc_ros, executable: x, remappings: {a: 1}}\n", "'remappings' must be a mapping"),
        ("- {package: glassloc_ros, executable: x, args: {a: 1}}\n", "'args' must be a list"),
    ],
)
def test_bad_launch_files_are_refused_naming_the_problem(folder, text, expected):
    (folder / "bad.yaml").write_text(text)
    with pytest.raises(LaunchFileError) as info:
        load_launch_file(folder / "bad.yaml")
    message = str(info.value)
    assert expected in message and str(folder / "bad.yaml") in message and "\n" not in message


def _fake_prefix(root):
    """A prefix with lib/glassloc_ros/lightfield_player that exits at once (never started by these tests)."""
    exe = root / "prefix" / "lib" / "glassloc_ros" / "lightfield_player"
    exe.parent.mkdir(parents=True)
    exe.write_text("#!/bin/sh\nexit 0\n")
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return str(root / "prefix")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("nodes: {a: 1\n", "not valid YAML"),
        ("- {package: glassloc_ros, executable: no_such_node}\n", "executable 'no_such_node' of package"),
        ("- {package: glassloc_ros, executable: lightfield_player, typo: 1}\n", "unknown key(s) ['typo']"),
    ],
)
def test_launch_main_exits_2_with_one_line_and_starts_nothing(folder, monkeypatch, capsys, text, expected):
    monkeypatch.setenv("AMENT_PREFIX_PATH", _fake_prefix(folder))
    (folder / "bad.yaml").write_text(text)
    code = launch_main([str(folder / "bad.yaml"), "--log-dir", str(folder / "logs")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("glassloc_launch: error: ") and expected in err and err.count("\n") == 1, err
    assert "Traceback" not in err and not (folder / "logs").exists()


def test_launch_main_refuses_a_missing_file(tmp_path, capsys):
    assert launch_main([str(tmp_path / "nope.yaml")]) == 2
    assert "cannot read the launch file" in capsys.readouterr().err


def test_launch_main_refuses_a_bad_domain_id(folder, monkeypatch, capsys):
    monkeypatch.setenv("AMENT_PREFIX_PATH", _fake_prefix(folder))
    monkeypatch.setenv("ROS_DOMAIN_ID", "abc")
    (folder / "ok.yaml").write_text("- {package: glassloc_ros, executable: lightfield_player}\n")
    assert launch_main([str(folder / "ok.yaml"), "--log-dir", str(folder / "logs")]) == 2
    assert "ROS_DOMAIN_ID must be a number" in capsys.readouterr().err
    assert os.environ["ROS_DOMAIN_ID"] == "abc"
