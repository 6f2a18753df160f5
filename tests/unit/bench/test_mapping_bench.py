"""``ffusion bench mapping``: its cases, its table and the target it reports."""

from ffframework.bench.mapping import DEFAULT_CASES, TARGET_MS, build_parser, render_markdown


def test_the_default_cases_are_the_run_defaults_and_the_grid_preset():
    assert DEFAULT_CASES == {"mlp": [], "grid": ["preset=grid"]}
    args = build_parser().parse_args(["--out", "x.json", "--case", "a=scene=grid,seed=1"])
    assert args.case == ["a=scene=grid,seed=1"] and args.threads == "2,1"


def test_the_table_reports_the_target_on_two_threads_only():
    case = {"case": "mlp", "scene": "ImapMLP", "scene_params": 1000, "samples_ms": []}
    result = {
        "cases": [
            {**case, "threads": 2, "step_ms": TARGET_MS + 1},
            {**case, "case": "grid", "threads": 2, "step_ms": TARGET_MS - 1},
            {**case, "threads": 1, "step_ms": 50.0},
        ],
        "profiles": {
            "grid": {
                "threads": 2,
                "steps": 3,
                "total_ms_per_step": 90.0,
                "top": [{"op": "aten::mm", "ms_per_step": 45.0, "share": 0.5}],
            }
        },
    }
    rows = render_markdown(result).splitlines()
    assert rows[2].startswith("| mlp | 2 | 101 |") and rows[2].endswith("| missed |")
    assert rows[3].startswith("| grid | 2 | 99 |") and rows[3].endswith("| met |")
    assert rows[4].endswith("| - |")
    assert "| `aten::mm` | 45.0 | 50 % |" in rows and any("`grid`" in r for r in rows)
