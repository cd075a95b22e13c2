"""The docs stay honest: a short README, links that resolve, every command shown is run somewhere.

Every command line in a ```bash / ```sh / ```console block of the docs (README.md, docs/*.md,
src/*/README.md, bench/README.md, config/reports/*.md and */README.md) must name a program that exists here and
be listed in COMMANDS, which says where it is run. Commands are matched by their program and
subcommand words (``tentacle-codesign experiment e1``, ``ros2 run tentacle_bringup bringup sim``):
the first argument that is not a lower-case word (an option, a path, a placeholder such as
``BAG...``) ends the match. Commands that exist only on a full ROS 2 install (ros2cli, rviz2,
apt) are shown in ```text blocks; a block of another kind may not hold a command runnable here.
"""
import ast
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
VENV = Path(sys.prefix)
SHELL_BLOCKS = ("bash", "sh", "console")
CODE_BLOCKS = ("python", "yaml", "json")  # code, not commands: never scanned
MAX_README_LINES = 200

# Where each documented command is run:
#   "path/to/test_x.py::test_name"  a test that runs it (the test must exist and mention the command's
#                                   last word, e.g. the subcommand);
#   "ci"                            run by .ci/run (which runs ./test, which runs tools/setup.sh);
#   "help"                          long-running commands only (experiments, benchmarks, the rig graph that
#                                   needs hardware, ./run's full protocol): this test runs `<command> --help`
#                                   and wants exit status 0, so the program and subcommand at least exist.
COMMANDS = {
    "./run": "help",
    "./run plot": "src/tentacle_bringup/test/test_docs.py::test_run_plot_writes_the_three_plots",
    "./test": "ci",
    "tools/setup.sh": "ci",
    # tentacle_model
    "tentacle-model solve": "src/tentacle_model/test/test_baseline_plots_cli.py::test_cli_solve_json_matches_solve",
    "tentacle-model plot": "src/tentacle_model/test/test_baseline_plots_cli.py::test_cli_plot_writes_three_pngs",
    "tentacle-model manifold-error": "src/tentacle_model/test/test_baseline_plots_cli.py::test_cli_manifold_error",
    "tentacle-model urdf": "src/tentacle_model/test/test_tf_urdf.py::test_cli_writes_the_urdf_to_a_file_or_stdout",
    "ros2 run tentacle_sim sim_node":
        "src/tentacle_sim/test/test_sim_node.py::test_a_second_sim_in_the_namespace_is_warned_about_and_its_leaving_too",
    # tentacle_driver
    "ros2 run tentacle_sim bus_emulator": "src/tentacle_driver/test/test_driver_node.py::test_driver_node_with_emulator",
    "ros2 run tentacle_driver driver_node":
        "src/tentacle_driver/test/test_lifecycle_driver.py::test_lifecycle_states_on_the_servos",
    "tentacle-driver scan":
        "src/tentacle_driver/test/test_setup_cli.py::test_scan_finds_every_servo_at_its_own_baud_and_nothing_elsewhere",
    "ros2 run tentacle_driver setup scan":
        "src/tentacle_driver/test/test_setup_cli.py::test_scan_finds_every_servo_at_its_own_baud_and_nothing_elsewhere",
    **{f"tentacle-driver {sub}":
       "src/tentacle_driver/test/test_setup_cli.py::test_factory_fresh_servo_set_id_set_baud_torque_reboot_factory_reset"
       for sub in ("set-id", "set-baud", "torque", "reboot", "factory-reset")},
    "tentacle-emulator-fault":
        "src/tentacle_sim/test/test_emulator_factory_state.py::test_factory_state_57600_and_random_initial_angles",
    "emulation-build build":
        "src/tentacle_sim/test/test_physical_chain.py::test_build_command_writes_the_build_with_its_provenance",
    # tentacle_vision
    "ros2 run tentacle_vision joint_estimator": "src/tentacle_vision/test/test_nodes.py::test_video_file_end_to_end",
    "tentacle-vision-render board": "src/tentacle_bringup/test/test_docs.py::test_render_board_writes_the_board",
    "tentacle-vision-calibrate intrinsics":
        "src/tentacle_vision/test/test_calibration.py::test_intrinsics_cli_writes_camera_info",
    "tentacle-vision-calibrate capture":
        "src/tentacle_vision/test/test_capture.py::test_calibrating_a_factory_fresh_camera_from_its_topic",
    "tentacle-vision-calibrate tags":
        "src/tentacle_bringup/test/test_any_cwd.py::test_every_console_script_from_another_directory",
    # tentacle_policy
    "ros2 run tentacle_policy recorder":
        "src/tentacle_policy/test/test_recorder.py::test_records_every_message_exactly_and_stops_cleanly_on_sigint",
    "ros2 run tentacle_policy recover":
        "src/tentacle_policy/test/test_recorder.py::test_recover_command_mends_a_killed_recorders_bag",
    "ros2 run tentacle_policy analyze":
        "src/tentacle_policy/test/test_analysis.py::test_bad_input_exits_2_naming_the_file_without_a_traceback",
    "tentacle-analyze": "src/tentacle_policy/test/test_analysis.py::test_bad_input_exits_2_naming_the_file_without_a_traceback",
    "ros2 run tentacle_policy identify":
        "src/tentacle_bringup/test/test_identify_run.py::test_an_excitation_bag_identifies_the_sim_nodes_design",
    # tentacle_codesign
    "tentacle-codesign train": "src/tentacle_codesign/test/test_cli.py::test_train_direct_writes_a_complete_run",
    "tentacle-codesign evaluate": "src/tentacle_codesign/test/test_cli.py::test_train_direct_writes_a_complete_run",
    "tentacle-codesign cmaes":
        "src/tentacle_codesign/test/test_experiments.py::test_cmaes_baseline_picks_the_best_candidate_and_resumes",
    "tentacle-codesign experiment e1": "src/tentacle_codesign/test/test_experiments.py::test_e1_sweeps_goals_in_local_processes",
    "tentacle-codesign experiment e2": "src/tentacle_codesign/test/test_experiments.py::test_e2_runs_both_stages_and_reports",
    "tentacle-codesign experiment manifold":
        "src/tentacle_codesign/test/test_experiments.py::test_manifold_analysis_writes_a_report",
    "tentacle-codesign export":
        "src/tentacle_codesign/test/test_export.py::test_export_writes_a_policy_that_runs_without_the_package",
    "tentacle-codesign experiment e3":
        "src/tentacle_codesign/test/test_seeds.py::test_a_seed_sweep_runs_each_seed_and_reports_intervals",
    "tentacle-codesign reproduce":
        "src/tentacle_codesign/test/test_reproducibility.py::test_reproduce_matches_a_recorded_run_and_catches_a_tampered_one",
    "tentacle-codesign finetune": "src/tentacle_codesign/test/test_finetune.py::"
                                  "test_finetune_exports_a_policy_for_the_identified_build_no_worse_than_the_original",
    # tentacle_bringup
    "ros2 run tentacle_bringup bringup sim": "src/tentacle_bringup/test/test_bringup.py::test_full_sim_graph",
    "ros2 run tentacle_bringup bringup rig": "help",
    # docs/real-rig.md: the first day, run in order on the factory-fresh emulated rig
    **{cmd: "src/tentacle_bringup/test/test_real_rig_procedure.py::test_first_day_on_a_factory_fresh_emulated_rig"
       for cmd in ("tentacle-bringup rig", "ros2 run tentacle_sim render_publisher")},
    "ros2 run tentacle_bringup bringup emulated":
        "src/tentacle_bringup/test/test_bringup.py::test_sigterm_leaves_no_process_behind",
    "tentacle-experiment":
        "src/tentacle_bringup/test/test_experiment.py::test_emulated_rig_two_plus_two_episodes_beat_the_paper",
    "tentacle-rig home": "src/tentacle_bringup/test/test_rig_driver_commands.py::"
                         "test_home_reboot_and_diag_on_the_emulated_driver",
    "tentacle-rig reboot": "src/tentacle_bringup/test/test_rig_driver_commands.py::"
                           "test_home_reboot_and_diag_on_the_emulated_driver",
    "tentacle-rig estop": "src/tentacle_bringup/test/test_rig_driver_commands.py::"
                          "test_estop_turns_the_torque_off_until_release",
    "tentacle-rig release": "src/tentacle_bringup/test/test_rig_driver_commands.py::"
                            "test_estop_turns_the_torque_off_until_release",
    "tentacle-rig start": "src/tentacle_bringup/test/test_rig_commands.py::"
                          "test_start_wait_runs_a_whole_episode_and_prints_its_outcome",
    "tentacle-rig stop": "src/tentacle_bringup/test/test_rig_commands.py::"
                         "test_stop_aborts_the_running_episode_and_the_waiting_start_says_so",
    "tentacle-diag": "src/tentacle_bringup/test/test_diag_command.py::"
                     "test_once_prints_one_line_per_status_and_exits_1_on_an_error",
    "ros2 run tentacle_bringup rig home": "src/tentacle_bringup/test/test_rig_failures.py::"
                                          "test_ctrl_c_while_waiting_for_a_service_exits_130_without_a_traceback",
    "ros2 run tentacle_bringup experiment":
        "src/tentacle_bringup/test/test_identify_run.py::test_an_excitation_bag_identifies_the_sim_nodes_design",
    # benchmarks: long runs by design
    "python bench/bench_solver.py": "help",
    "python bench/bench_sim_node.py": "help",
    "python bench/bench_vision.py": "help",
    "python bench/bench_driver.py": "help",
    "python bench/bench_estop.py": "help",
    "python bench/bench_rig_under_load.py": "help",
    "python bench/bench_env.py": "help",
    "python bench/bench_ppo_pendulum.py": "help",
    "python bench/bench_training.py": "help",
    "python bench/bench_policy.py": "help",
    "python bench/bench_recorder.py": "help",
    "python bench/bench_emulated_rig.py": "help",
}

REPO_SCRIPTS = ("./run", "./test", "tools/setup.sh")
WORD = re.compile(r"[a-z][a-z0-9_-]*\Z")


def doc_files() -> list[Path]:
    files = [REPO / "README.md", REPO / "bench" / "README.md"]
    files += sorted((REPO / "docs").glob("*.md")) + sorted(REPO.glob("src/*/README.md"))
    files += sorted((REPO / "config" / "reports").glob("*.md")) + sorted((REPO / "config" / "reports").glob("*/README.md"))
    return files


def rel(path: Path) -> str:
    return str(path.relative_to(REPO))


@dataclass
class Block:
    path: Path
    line: int  # 1-based line of the opening fence
    lang: str
    lines: list[tuple[int, str]]  # (1-based line number, text)


def blocks(path: Path) -> list[Block]:
    """Fenced blocks of a markdown file; an opening fence without a language is an error."""
    found, current = [], None
    for n, text in enumerate(path.read_text().split("\n"), 1):
        if text.lstrip().startswith("```"):
            if current is None:
                current = Block(path, n, text.strip()[3:].strip().split(" ")[0], [])
            else:
                found.append(current)
                current = None
        elif current is not None:
            current.lines.append((n, text))
    assert current is None, f"{rel(path)}:{current.line}: code block never closed"
    return found


def command_lines(block: Block) -> list[tuple[int, str]]:
    """(line, command) of a shell block: continuations joined, comments and console output dropped."""
    out, pending, start = [], "", 0
    for n, text in block.lines:
        if block.lang == "console":
            if not pending and not text.startswith("$ "):
                continue
            text = text[2:] if not pending else text
        if not pending:
            start = n
        if text.rstrip().endswith("\\"):
            pending += text.rstrip()[:-1] + " "
            continue
        line, pending = (pending + text).strip(), ""
        if line and not line.startswith("#"):
            out.append((start, line))
    return out


@dataclass
class Command:
    key: str           # program and subcommand words, the key of COMMANDS
    argv: list[str]    # how to start that program and subcommand here
    problem: str = ""  # why the program does not exist here ('' = it does)


def parse(line: str) -> Command:
    """The program and subcommand of a command line, and whether that program exists here."""
    tokens = shlex.split(line, comments=True)
    while tokens and re.match(r"[A-Za-z_][A-Za-z0-9_]*=", tokens[0]):
        tokens = tokens[1:]  # VAR=value prefixes
    program, rest = tokens[0], tokens[1:]
    if program.startswith(".venv/bin/"):
        program = program[len(".venv/bin/"):]
    if program in REPO_SCRIPTS:
        exe = REPO / program
        argv, key = [str(exe)], program
        problem = "" if exe.is_file() and os.access(exe, os.X_OK) else f"{program}: no such executable script"
    elif program == "python":
        script = rest[0] if rest else ""
        argv, key, rest = [str(VENV / "bin" / "python"), str(REPO / script)], f"python {script}", rest[1:]
        problem = "" if script.startswith("bench/") and (REPO / script).is_file() else \
            f"python {script}: only .venv/bin/python bench/X.py with an existing X is shown"
    elif program == "ros2":
        if rest[:1] != ["run"] or len(rest) < 3:
            return Command(line, [], "only `ros2 run PKG EXE` exists here: show full-install commands in a ```text block")
        pkg, exe = rest[1], rest[2]
        argv, key, rest = [str(VENV / "bin" / "ros2"), "run", pkg, exe], f"ros2 run {pkg} {exe}", rest[3:]
        problem = "" if (VENV / "lib" / pkg / exe).is_file() else f"ros2 run {pkg} {exe}: no .venv/lib/{pkg}/{exe}"
    else:
        argv, key = [str(VENV / "bin" / program)], program
        problem = "" if (VENV / "bin" / program).is_file() else f"{program}: no such console script in .venv/bin"
    for word in rest:
        if not WORD.match(word):
            break
        argv.append(word)
        key += f" {word}"
    return Command(key, argv, problem)


def documented_commands() -> list[tuple[str, Command]]:
    """(file:line, command) of every command line of every shell block of the docs."""
    return [(f"{rel(b.path)}:{n}", parse(line)) for path in doc_files() for b in blocks(path)
            if b.lang in SHELL_BLOCKS for n, line in command_lines(b)]


def test_readme_is_short_and_its_quick_start_is_two_commands():
    text = (REPO / "README.md").read_text()
    assert len(text.rstrip("\n").split("\n")) <= MAX_README_LINES, "README.md: more than 200 lines"
    quick = text.split("\n## Quick start\n", 1)[1].split("\n## ", 1)[0]
    fenced = [b for b in blocks(REPO / "README.md") if f"```{b.lang}" in quick
              and all(line in quick for _, line in b.lines)]
    assert len(fenced) == 1 and fenced[0].lang in SHELL_BLOCKS, "README.md quick start: one shell block"
    assert [line for _, line in command_lines(fenced[0])] == ["./run", "./test"]


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    inside = {n for b in blocks(path) for n, _ in b.lines}
    return {github_anchor(t.lstrip("#")) for n, t in enumerate(path.read_text().split("\n"), 1)
            if t.startswith("#") and n not in inside}


def test_every_relative_link_resolves():
    broken = []
    for path in doc_files():
        inside = {n for b in blocks(path) for n, _ in b.lines}
        for n, text in enumerate(path.read_text().split("\n"), 1):
            if n in inside:
                continue
            for target in re.findall(r"\]\(([^)\s]+)\)", text):
                if re.match(r"[a-z]+:", target):
                    continue  # http:, https:, mailto:
                file, _, anchor = target.partition("#")
                dest = (path.parent / file).resolve() if file else path
                if not dest.exists():
                    broken.append(f"{rel(path)}:{n}: {target}: no such file")
                elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                    broken.append(f"{rel(path)}:{n}: {target}: no heading #{anchor} in {dest.name}")
    assert not broken, "\n".join(broken)


def test_every_code_block_is_tagged_and_commands_runnable_here_are_in_shell_blocks():
    runnable = re.compile(r"(\$ )?(\./run|\./test|tools/setup\.sh|\.venv/|ros2 run |tentacle-|emulation-build)")
    wrong = []
    for path in doc_files():
        for b in blocks(path):
            if not b.lang:
                wrong.append(f"{rel(path)}:{b.line}: code block without a language (bash, text, python, ...)")
            elif b.lang not in SHELL_BLOCKS + CODE_BLOCKS:
                wrong += [f"{rel(path)}:{n}: a command runnable here in a ```{b.lang} block: use ```bash"
                          for n, t in b.lines if runnable.match(t.strip())]
        # indented code blocks would escape the check: none may start with a program
        lines = path.read_text().split("\n")
        wrong += [f"{rel(path)}:{n + 1}: indented command: use a ```bash block"
                  for n in range(1, len(lines)) if lines[n - 1].strip() == "" and lines[n].startswith("    ")
                  and runnable.match(lines[n].strip())]
    assert not wrong, "\n".join(wrong)


def test_every_documented_command_exists_and_is_run_somewhere():
    problems, used = [], set()
    for where, cmd in documented_commands():
        if cmd.problem:
            problems.append(f"{where}: {cmd.problem}")
        elif cmd.key not in COMMANDS:
            problems.append(f"{where}: `{cmd.key}` is not in COMMANDS of {rel(Path(__file__))}: "
                            "map it to the test that runs it, 'ci' or (a long run) 'help'")
        used.add(cmd.key)
    problems += [f"COMMANDS: `{key}` is not shown in any doc any more: remove it" for key in COMMANDS if key not in used]
    assert not problems, "\n".join(problems)


def ci_scripts() -> str:
    """The text of .ci/run and of the repository scripts it runs (./test)."""
    text = (REPO / ".ci" / "run").read_text()
    return text + "".join((REPO / s).read_text() for s in REPO_SCRIPTS if s in text)


def test_every_mapping_names_a_real_place():
    wrong = []
    for key, where in COMMANDS.items():
        program = key.split()[0]
        if where == "ci":
            if not re.search(rf"(^|\s){re.escape(program)}(\s|$)", ci_scripts(), re.M):
                wrong.append(f"`{key}`: 'ci', but .ci/run does not run {program}")
        elif where != "help":
            file, _, name = where.partition("::")
            if not (REPO / file).is_file():
                wrong.append(f"`{key}`: {file} does not exist")
                continue
            source = (REPO / file).read_text()
            tests = {n.name: ast.get_source_segment(source, n) for n in ast.walk(ast.parse(source))
                     if isinstance(n, ast.FunctionDef)}
            last = key.split()[-1].removeprefix("tentacle-").removesuffix(".py")
            if name not in tests:
                wrong.append(f"`{key}`: no test function {name} in {file}")
            elif last not in tests[name]:
                wrong.append(f"`{key}`: {where} never mentions {last!r}: is it the test that runs it?")
    assert not wrong, "\n".join(wrong)


HELP_COMMANDS = sorted(key for key, where in COMMANDS.items() if where == "help")


@pytest.mark.parametrize("key", HELP_COMMANDS)
def test_long_running_commands_answer_help(key):
    shown = {cmd.key: cmd for _, cmd in documented_commands()}
    assert key in shown, f"`{key}` is not shown in the docs"
    env = {k: v for k, v in os.environ.items() if k != "_ROS_WHEELS_BOOTSTRAP_COMPLETE"}
    result = subprocess.run(shown[key].argv + ["--help"], capture_output=True, text=True, timeout=300,
                            cwd=REPO, env=env)
    assert result.returncode == 0, f"{key} --help: exit {result.returncode}\n{result.stderr[-2000:]}"
    assert "usage" in result.stdout.lower(), f"{key} --help printed no usage:\n{result.stdout[-2000:]}"


# Commands the docs show that no other test runs as such: run here, as documented.

def test_run_plot_writes_the_three_plots(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "_ROS_WHEELS_BOOTSTRAP_COMPLETE"}
    result = subprocess.run([str(REPO / "run"), "plot", "--out", str(tmp_path)], capture_output=True, text=True,
                            timeout=600, cwd=REPO, env=env)
    assert result.returncode == 0, result.stderr[-2000:]
    for name in ("chain.png", "workspace.png", "manifold.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name


def test_render_board_writes_the_board(tmp_path):
    import cv2

    out = tmp_path / "board.png"
    result = subprocess.run([str(VENV / "bin" / "tentacle-vision-render"), "board", "--output", str(out)],
                            capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    board = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert board is not None and board.min() == 0 and board.max() == 255  # black squares on white
