"""Issue 16's probes of the inputs, the limits and the command line: each ends in one clear line and the
documented exit code (0 ok, 1 task failed, 2 usage or configuration), never a traceback, and nothing starts
before the input is known to be good."""

from __future__ import annotations

import json
import shutil
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import httpx2
import pytest

from arrc_bt import cli, strict, terminal
from arrc_bt.config import ConfigError, load_config
from arrc_bt.config.rated import RATED, beyond_table_i, loud_line
from arrc_bt.planners.anthropic import AnthropicPlanner
from arrc_bt.planners.base import PlannerError, PlanRequest
from arrc_bt.planners.openai_compat import OpenAICompatPlanner

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "examples" / "plans" / "screwdriver_to_tray.json"
CFG = load_config(ROOT / "config")


@pytest.fixture()
def no_cell(monkeypatch):
    """Fail the test if anything tries to build a cell (start the simulator)."""
    def refuse(*args, **kwargs):
        raise AssertionError("a cell was built before the input was checked")

    monkeypatch.setattr("arrc_bt.backends.make_cell", refuse)
    monkeypatch.setattr("arrc_bt.pipeline.make_cell", refuse)
    monkeypatch.setattr("arrc_bt.cli.make_cell", refuse)


def run(capsys, *argv):
    """``arrc argv`` in this process: (exit code, stdout, stderr); argparse's own refusals included."""
    try:
        code = cli.main(list(argv))
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def plan_file(tmp_path, text: str | bytes, name="plan.json") -> str:
    p = tmp_path / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return str(p)


# ---------------------------------------------------------------------------------------------- plan files


def test_plan_nested_a_thousand_deep_is_one_clear_refusal(capsys, tmp_path):
    deep = '{"goal": "g", "steps": ' + "[" * 1000 + "]" * 1000 + "}"
    code, _, err = run(capsys, "validate", plan_file(tmp_path, deep))
    assert code == 2 and "nested more than" in err and "RecursionError" not in err


def test_utf16_plan_file_is_named_as_such(capsys, tmp_path):
    text = PLAN.read_text(encoding="utf-8")
    code, _, err = run(capsys, "validate", plan_file(tmp_path, text.encode("utf-16")))
    assert code == 2 and "UTF-16" in err and "UTF-8" in err


def test_duplicate_key_in_a_plan_names_key_and_line(capsys, tmp_path):
    text = '{"goal": "g",\n "steps": [{"action": "WAIT", "params": {"seconds": 1,\n "seconds": 500}}]}'
    code, _, err = run(capsys, "validate", plan_file(tmp_path, text))
    assert code == 2 and "'seconds' appears twice" in err and "line 3" in err


def test_a_200000_step_plan_is_refused_by_its_size_before_parsing(capsys, tmp_path):
    step = '{"action": "WAIT", "params": {"seconds": 1}}'
    huge = '{"goal": "g", "steps": [' + ", ".join([step] * 200_000) + "]}"
    code, _, err = run(capsys, "validate", plan_file(tmp_path, huge))
    assert code == 2 and f"{strict.MAX_PLAN_BYTES}-byte limit" in err


def test_escape_sequences_in_a_goal_never_reach_the_terminal(capsys, tmp_path):
    doc = json.loads(PLAN.read_text(encoding="utf-8"))
    doc["goal"] = "\x1b]0;owned\x07\x1b[2J\x1b[32mSUCCESS\u202e" + "x" * 300
    code, out, err = run(capsys, "validate", plan_file(tmp_path, json.dumps(doc)))
    assert code == 0
    assert "\x1b" not in out + err and "\x07" not in out and "\u202e" not in out
    assert "\\x1b]0;owned" in out and "more characters not shown" in out


# --------------------------------------------------------------------------------------- run and plan values


@pytest.mark.parametrize("argv, says", [
    (["run", "x", "--seed", "-1"], "--seed"),
    (["plan", "x", "-k", "0"], "-k"),
    (["kb", "query", "x", "-k", "0"], "-k"),
    (["run", "x", "--max-replans", "-1"], "--max-replans"),
    (["run", "x", "--max-reprompts", "-2"], "--max-reprompts"),
    (["run", "x", "--timeout", "nan"], "--timeout"),
    (["calibrate", "hand-eye", "--poses", "0"], "--poses"),
    (["calibrate", "hand-eye", "--poses", "1"], "--poses"),
    (["scene", "show", "default", "--seed", "-5"], "--seed"),
])
def test_out_of_range_numbers_are_usage_errors(capsys, no_cell, argv, says):
    code, _, err = run(capsys, *argv)
    assert code == 2 and says in err


@pytest.mark.parametrize("rate", ["1e-9", "0", "-60", "nan", "5000"])
def test_rate_has_the_config_bounds(capsys, no_cell, rate):
    code, _, err = run(capsys, "run", "pick up the screwdriver", "--rate", rate)
    assert code == 2 and "--rate" in err and "[1, 1000] Hz" in err


@pytest.mark.parametrize("pace", ["0", "-1", "nan", "1e6"])
def test_pace_is_positive_and_bounded(capsys, no_cell, pace):
    code, _, err = run(capsys, "run", "pick up the screwdriver", "--pace", pace)
    assert code == 2 and f"--pace {float(pace):g}: out of range" in err


def test_a_real_cell_cannot_be_paced(capsys, no_cell):
    code, _, err = run(capsys, "run", "pick up the screwdriver", "--cell", "xarm", "--robot-ip", "192.168.1.10",
                       "--pace", "1")
    assert code == 2 and "only the twin can be paced" in err


@pytest.mark.parametrize("instruction", ["   ", "", "\t\n"])
def test_blank_instruction_is_refused_before_the_simulator(capsys, no_cell, instruction):
    code, _, err = run(capsys, "run", instruction)
    assert code == 2 and "instruction is empty" in err


def test_a_10_mb_instruction_is_refused_and_not_echoed(capsys, no_cell):
    code, out, err = run(capsys, "plan", "pick up the screwdriver " * 420_000)
    assert code == 2 and "characters long" in err
    assert len(out + err) < 1000


def test_video_with_an_unknown_format_is_refused_before_the_simulator(capsys, no_cell):
    code, _, err = run(capsys, "run", "--plan", str(PLAN), "--video", "x.txt")
    assert code == 2 and ".mp4" in err


def test_record_folder_that_is_not_empty_is_refused_before_the_simulator(capsys, no_cell, tmp_path):
    (tmp_path / "summary.json").write_text("{}")
    code, _, err = run(capsys, "run", "--plan", str(PLAN), "--record", str(tmp_path))
    assert code == 2 and "not empty" in err


def test_output_paths_are_checked_first(capsys, no_cell, tmp_path):
    code, _, err = run(capsys, "render", str(PLAN), "--dot", str(tmp_path / "missing" / "tree.dot"))
    assert code == 2 and "does not exist" in err
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    code, _, err = run(capsys, "scene", "show", "default", "--out", str(a_file))
    assert code == 2 and "not a folder" in err


def test_ctrl_c_during_start_up_is_one_line_and_exit_1(capsys, monkeypatch, tmp_path):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("arrc_bt.pipeline.open_cell", interrupted)
    code, _, err = run(capsys, "run", "--plan", str(PLAN), "--record", str(tmp_path / "r"))
    assert code == 1 and "during start-up: nothing moved" in err and len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------------------------------------- configs


def _config_copy(tmp_path) -> Path:
    dest = tmp_path / "config"
    shutil.copytree(ROOT / "config", dest)
    return dest


def _edit_robot(folder: Path, old: str, new: str) -> None:
    robot = folder / "robot.yaml"
    text = robot.read_text(encoding="utf-8")
    assert old in text
    robot.write_text(text.replace(old, new, 1), encoding="utf-8")


def test_a_duplicate_key_cannot_override_a_cap(tmp_path):
    folder = _config_copy(tmp_path)
    _edit_robot(folder, "  max_tcp_speed_mm_s: 150.0", "  max_tcp_speed_mm_s: 150.0\n  max_tcp_speed_mm_s: 500.0")
    with pytest.raises(ConfigError) as exc:
        load_config(folder)
    text = str(exc.value)
    assert "robot.yaml" in text and "duplicate key 'max_tcp_speed_mm_s'" in text and "line 8" in text


@pytest.mark.parametrize("key, old, value", [
    ("max_tcp_speed_mm_s", "150.0", "5000.0"),
    ("max_joint_speed_deg_s", "30.0", "3000.0"),
    ("gripper_max_force", "100.0", "150.0"),
])
def test_a_cap_above_the_rated_envelope_is_refused_with_file_and_key(tmp_path, key, old, value):
    folder = _config_copy(tmp_path)
    _edit_robot(folder, f"  {key}: {old}", f"  {key}: {value}")
    with pytest.raises(ConfigError) as exc:
        load_config(folder)
    assert f"limits.{key}" in str(exc.value) and "rated" in str(exc.value)
    assert f"{RATED[key].value:g}" in str(exc.value)


def test_a_cap_beyond_table_i_loads_but_is_named_loudly(tmp_path):
    folder = _config_copy(tmp_path)
    _edit_robot(folder, "  max_tcp_speed_mm_s: 150.0", "  max_tcp_speed_mm_s: 250.0")
    cfg = load_config(folder)
    assert beyond_table_i(cfg.limits) == ["limits.max_tcp_speed_mm_s 250 (Table I: 150)"]
    assert "TABLE I" in loud_line(cfg.limits)
    assert beyond_table_i(CFG.limits) == [] and loud_line(CFG.limits) is None


def test_a_utf16_config_file_is_a_config_error(tmp_path, capsys):
    folder = _config_copy(tmp_path)
    robot = folder / "robot.yaml"
    robot.write_bytes(robot.read_text(encoding="utf-8").encode("utf-16"))
    code, _, err = run(capsys, "--config", str(folder), "validate", str(PLAN))
    assert code == 2 and "robot.yaml" in err and "UTF-16" in err


# --------------------------------------------------------------------------------------------- model replies


def _request():
    return PlanRequest(instruction="pick up the bottle", config=CFG)


DEEP_BODY = b'{"id": "x", "content": ' + b"[" * 1000 + b"]" * 1000 + b"}"


def _claude_with(handler, **kw):
    return AnthropicPlanner(api_key="sk-test", max_retries=0, timeout_s=5,
                            http_client=httpx2.Client(transport=httpx2.MockTransport(handler)), **kw)


def test_a_deeply_nested_body_is_a_planner_error_for_both_model_planners():
    def deep(request):
        return httpx2.Response(200, content=DEEP_BODY, headers={"content-type": "application/json"})

    with pytest.raises(PlannerError, match="nested more than"):
        _claude_with(deep).plan(_request())
    openai = OpenAICompatPlanner(llm_url="http://127.0.0.1:9/v1", max_retries=0, timeout_s=5, mode="plain",
                                 http_client=httpx2.Client(transport=httpx2.MockTransport(deep)))
    with pytest.raises(PlannerError, match="nested more than"):
        openai.plan(_request())


class Silent:
    """A loopback endpoint that accepts requests and never answers (until the test ends)."""

    def __init__(self):
        self.hits = 0
        self.done = threading.Event()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                outer.hits += 1
                outer.done.wait(10)

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self):
        self.done.set()
        self.server.shutdown()
        self.server.server_close()


@pytest.mark.parametrize("which", ["anthropic", "openai"])
def test_a_silent_endpoint_costs_one_deadline_and_the_message_says_which(which):
    silent = Silent()
    try:
        if which == "anthropic":
            planner = AnthropicPlanner(api_key="k", base_url=silent.url, timeout_s=1.0, max_retries=2)
        else:
            planner = OpenAICompatPlanner(llm_url=silent.url + "/v1", timeout_s=1.0, max_retries=2, mode="plain")
        t0 = time.monotonic()
        with pytest.raises(PlannerError, match=r"did not answer within 1 s, the planner's deadline") as exc:
            planner.plan(_request())
        elapsed = time.monotonic() - t0
    finally:
        silent.close()
    assert "Traceback" not in str(exc.value)
    assert silent.hits == 1                       # no retry of a request that used the whole deadline
    assert elapsed < 3.0                          # one deadline, not (1 + retries) of them


def test_transient_errors_are_retried_within_the_deadline():
    seen = []

    def busy(request):
        seen.append(request)
        return httpx2.Response(529, json={"type": "error", "error": {"type": "overloaded_error", "message": "busy"}})

    planner = AnthropicPlanner(api_key="k", max_retries=1, timeout_s=5,
                               http_client=httpx2.Client(transport=httpx2.MockTransport(busy)))
    with pytest.raises(PlannerError, match="overloaded"):
        planner.plan(_request())
    assert len(seen) == 2                         # the first try and one retry, both inside the 5 s


# ------------------------------------------------------------------------------------------------ terminal


def test_clean_makes_every_control_and_reordering_character_visible():
    text = "ok\tline\n\x1b[31mred\x1b]8;;http://x\x07link\x9b2J\x7f\u202ertl\r"
    cleaned = terminal.clean(text)
    assert "\t" in cleaned and "\n" in cleaned
    for c in "\x1b\x07\x9b\x7f\u202e\r":
        assert c not in cleaned
    assert "\\x1b[31mred" in cleaned and "\\u202e" in cleaned


def test_safe_stream_cuts_only_over_long_lines():
    class Sink:
        def __init__(self):
            self.parts = []

        def write(self, s):
            self.parts.append(s)

    sink = Sink()
    stream = terminal.SafeStream(sink, max_line=50)
    stream.write("short\n" + "y" * 10_000 + "\n")
    out = "".join(sink.parts)
    assert out.startswith("short\n") and "9950 more characters not shown" in out and len(out) < 200


def test_a_reader_that_goes_away_does_not_stop_the_run_at_the_next_print():
    """``arrc run … | head``: once head exits, a print must not raise mid-motion; later output is dropped."""
    import os

    read_fd, write_fd = os.pipe()
    os.close(read_fd)                                   # the reader is gone before anything is written
    with os.fdopen(write_fd, "w", buffering=1) as pipe_end:
        stream = terminal.SafeStream(pipe_end)
        stream.write("tick 1\n")                        # line-buffered: the write reaches the closed pipe
        stream.flush()
        assert stream.reader_gone
        stream.write("tick 2\n")
        stream.flush()                                  # and the interpreter's last flush has nowhere to fail
