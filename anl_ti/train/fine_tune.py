"""`anl transfer maze3d-to-office --fine-tune MINUTES`: a Maze3D ANL checkpoint on the office before and
after MINUTES of A3C on the office (lights on, the paper's split), both figures on the same test episodes.

The fine-tuning is `anl train office` started from the checkpoint's best model (`TrainConfig.init_policy`),
seeing through the checkpoint's own perception; its CNN, if it has one, comes with the model, so there
is no warm start. The fine-tuned checkpoint is an office one (`anl eval office --checkpoint FILE`).
"""
from pathlib import Path
from typing import Callable

from anl_ti.errors import AnlError
from anl_ti.evaluate import EvalRequest, eval_request, run_eval
from anl_ti.models.checkpoint import checkpoint_perception
from anl_ti.train.a3c import check_config, check_training_memory, train, train_config

DEFAULT_OUTPUT = "office-from-maze3d.pt"  # in the current directory, as maze2d's training default


def fine_tune_transfer(request: EvalRequest, minutes: float, output: str | None = None, workers: int | None = None,
                       envs_per_worker: int | None = None, validation_episodes: int | None = None,
                       report: Callable[[str, dict], None] | None = None) -> dict:
    """The transfer's figures without fine-tuning, then with: {"before": ..., "after": ..., "training": ...}.
    The training's config, output and memory are checked before the first evaluation."""
    output = output or DEFAULT_OUTPUT
    if Path(output).exists():
        raise AnlError(f"{output} exists: choose another -o for the fine-tuned checkpoint")
    config = train_config(request.env, perception=checkpoint_perception(request.checkpoint), minutes=minutes,
                          output=output, workers=workers, envs_per_worker=envs_per_worker,
                          validation_episodes=validation_episodes, warmup_minutes=0.0, seed=request.seed,
                          init_policy=request.checkpoint)
    check_config(config)
    check_training_memory(config)
    before = run_eval(request)
    trained = train(config, report)
    lights = dict(request.env_options)["lights"]
    after = run_eval(eval_request(request.env, None, None, "anl", checkpoint=trained.output, lights=lights,
                                  episodes=request.episodes, seed=request.seed))
    return {"before": before, "after": after, "training": trained.__dict__}
