"""The Warp latency probe's parts that need no GPU: its arguments and its count of a compiled
program's instructions (the probe itself runs where warp-lang and a GPU are)."""

import pytest

from benchmarks import warp_latency


def test_option_sets_keep_a_flag_whose_value_has_commas():
    args = warp_latency.parse_args(
        [
            "--option-set",
            "cb:xla_gpu_enable_command_buffer=FUSION,WHILE,xla_gpu_graph_min_graph_size=1",
        ]
    )
    assert args.option_sets == {
        "default": (),
        "cb": (
            ("xla_gpu_enable_command_buffer", "FUSION,WHILE"),
            ("xla_gpu_graph_min_graph_size", 1),
        ),
    }


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--option-set", "nameonly"], "expected name:flag=value"),
        (["--graph-modes", "CUDA"], "unknown program or graph mode ['CUDA']"),
        (["--programs", "loop,step"], "unknown program or graph mode ['step']"),
    ],
)
def test_bad_arguments_are_refused_naming_the_value(argv, message, capsys):
    with pytest.raises(SystemExit):
        warp_latency.parse_args(argv)
    assert message in capsys.readouterr().err


class _Compiled:
    def __init__(self, text):
        self.text = text

    def as_text(self):
        return self.text


def test_hlo_counts_find_the_computation_that_holds_the_step():
    text = "\n".join(
        [
            "%body (p: f32[2]) -> f32[2] {",
            "  %a = f32[2] copy(f32[2] %p)",
            "  %b = f32[2] fusion(f32[2] %a), kind=kLoop",
            '  %c = f32[2] custom-call(f32[2] %b), custom_call_target="warp"',
            "  ROOT %d = f32[2] copy(f32[2] %c)",
            "}",
            "ENTRY %main (x: f32[2]) -> f32[2] {",
            "  %w = f32[2] while(f32[2] %x), body=%body",
            "  ROOT %e = f32[2] copy(f32[2] %w)",
            "}",
        ]
    )
    counts = warp_latency.hlo_counts(_Compiled(text))
    assert counts["custom_calls"] == 1 and counts["whiles"] == 1 and counts["copies"] == 3
    assert counts["step_body"] == dict(instructions=4, copies=2, fusions=1, custom_calls=1)
