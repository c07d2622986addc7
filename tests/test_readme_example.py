"""The README's Python example runs as written and gives what its comments say."""

import re
from pathlib import Path

import torch

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_readme_python_example_runs_as_written():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) == 1
    torch.manual_seed(0)
    env: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), env)  # noqa: S102 - the repository's own documentation
    out, parts, pose = env["out"], env["parts"], env["pose"]
    assert out.cur.x.shape == (2, 3) and out.x_rel.shape == (2, 3) and out.q_rel.shape == (2, 4)
    assert {"L_Gx", "L_Gq", "L_Cx", "L_Cq", "L_Rx", "L_Rq", "L_metric"} <= set(parts)
    assert torch.isfinite(env["total"]) and env["model"].gpru.fc.weight.grad is not None
    assert pose.x.shape == (2, 3) and pose.q.shape == (2, 4) and not env["model"].training
