"""The README's own generated blocks (tools/readme_blocks.py lists them with the others): the
worked example's output and the recommendation, each computed from the command it names."""

from __future__ import annotations

from pathlib import Path

from readme_run import Block, and_list, g, twip_json, twip_stdout

__all__ = ["make_worked_example", "make_recommend", "render_recommend"]


def make_worked_example(block: Block, tmp: Path) -> str:
    """What ``twip simulate --t-end 10`` prints, as a text block."""
    return "```text\n" + twip_stdout(block.commands[0]).rstrip() + "\n```"


def render_recommend(d: dict) -> str:
    """The sentence of the README's recommendation from ``twip design --sensors nxt --json``: which
    laws are certified for the loop that runs, and which of them also hold every robot of the box
    at the sensors' period (``box.certified``), with the worst spectral radius over the box."""
    laws = d["laws"]
    certified = [n for n, c in laws.items() if c["certified"]]
    robust = [n for n, c in laws.items() if c["certified"] and c["box"]["certified"]]
    fragile = [n for n in certified if n not in robust]
    period = d["sensors"].get("period")
    spread = max((max(c["box"].get("spread", {0: 0.2}).values()) for c in laws.values()), default=0.2)
    at = f" at the sensors' {g(period * 1000)} ms period" if period else ""
    text = [f"On the NXT loop ({d['robot']}){at}, {len(certified)} of {len(laws)} laws are certified "
            f"({and_list(certified) or 'none'})."]
    if robust:
        worst = {n: laws[n]["box"]["nominal_period"] for n in robust}
        verb = "holds" if len(robust) == 1 else "hold"
        text.append(f"{and_list(robust)} also {verb} every robot of the +-{g(100 * spread)} % parameter box (largest "
                    f"spectral radius per call over the box {g(max(worst.values()), 4)}, below 1)")
    if fragile:
        worst = {n: laws[n]["box"]["nominal_period"] for n in fragile}
        verb = "does" if len(fragile) == 1 else "do"
        text.append(f"{and_list(fragile)} {verb} not (up to {g(max(worst.values()), 3)} over the box): on this loop "
                    "they are certified for the nominal robot only")
    text = [text[0], "; ".join(text[1:]) + "."] if len(text) > 1 else text
    if fragile and period:
        text.append(f"That is a claim about this loop ({g(period * 1000)} ms, sensor readings); the report's "
                    "robustness study is another loop (the full state at the default rate) and counts its own "
                    "robots, so a law can hold its box there and not here.")
    smc = laws.get("smc")
    if smc is not None and "smc" in robust:
        others = [n for n in robust if n != "smc"]
        text.append("So `smc` is the default, on the robust surface (the row `smc-robust` of `twip simulate` and "
                    "`twip report`): it holds the box on this loop, and it is the law the paper compares"
                    + (f"; {and_list(others)} hold the box too and are there to compare (the report measures "
                       "how each fares)" if others else "") + ".")
    return " ".join(text)


def make_recommend(block: Block, tmp: Path) -> str:
    return render_recommend(twip_json(block.commands[0]))
