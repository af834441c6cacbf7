"""The optimizer the training processes share: Adam whose state lives in shared memory, and the
hand-off of a process's local gradients to the shared parameters."""
import torch

from anl_ti.errors import AnlError


def new_adam_state(model: torch.nn.Module) -> list[dict]:
    """Adam's per-parameter state, allocated up front in shared memory."""
    state = []
    for parameter in model.parameters():
        state.append({
            "step": torch.zeros((), dtype=torch.float32).share_memory_(),
            "exp_avg": torch.zeros_like(parameter).share_memory_(),
            "exp_avg_sq": torch.zeros_like(parameter).share_memory_(),
        })
    return state


def shared_adam(model: torch.nn.Module, state: list[dict], config) -> torch.optim.Adam:
    """An Adam over `model` whose state is the shared tensors in `state`; `config` has learning_rate,
    adam_betas and adam_eps (a TrainConfig)."""
    optimizer = torch.optim.Adam(
        model.parameters(), lr=config.learning_rate, betas=config.adam_betas, eps=config.adam_eps, foreach=False
    )
    for parameter, parameter_state in zip(model.parameters(), state):
        optimizer.state[parameter] = parameter_state
    return optimizer


def adam_state_to_save(state: list[dict]) -> list[dict]:
    return [{key: tensor.clone() for key, tensor in entry.items()} for entry in state]


def load_adam_state(state: list[dict], saved: list[dict]) -> None:
    if len(saved) != len(state):
        raise AnlError("the checkpoint's optimizer state does not match the policy")
    for entry, saved_entry in zip(state, saved):
        for key, tensor in entry.items():
            tensor.copy_(saved_entry[key])


def hand_gradients(local: torch.nn.Module, shared: torch.nn.Module) -> None:
    """Give the local gradients to the shared parameters (their .grad is per process)."""
    for local_parameter, shared_parameter in zip(local.parameters(), shared.parameters()):
        shared_parameter.grad = local_parameter.grad
