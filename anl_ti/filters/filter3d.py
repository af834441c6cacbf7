"""The Maze3D Bayes filter behind the Filter interface: reset(env, likelihood), step(belief, actions, likelihood, env).

Two paths give the same belief:
- fused (no grad): one `kernels.filter3d.filter_step` launch per step for all B
  environments does the transition, the correction and the belief's max and
  argmax;
- differentiable (grad enabled and the likelihood requires grad, e.g. a
  perceptual CNN trained through the belief update): `MotionTransition`, an
  autograd Function whose backward is the adjoint transition kernel, then
  `correct`, in torch ops, differentiable in both the predicted belief and the
  likelihood.
The same two halves are there apart, `predict` then `update` (anl_ti/pipeline.py's
PerceptionFilter: the likelihood asked for on the predicted belief's support).
Correction: Bel = Bel_bar * Lik / Z over free cells; if Z == 0 the normalised
likelihood, and if that is 0 too the uniform prior over free states. Wall cells
carry no mass. The motion model is `anl_ti.filters.motion3d`.
"""
import numpy as np
import torch

from anl_ti.conventions import NUM_ACTIONS, NUM_ORIENTATIONS, WALL
from anl_ti.errors import AnlError
from anl_ti.filters.motion3d import MotionModel, MotionStencil, build_motion_stencil
from anl_ti.runtime import ti
from kernels.filter3d import correct_step, filter_step, transition, transition_adjoint

TAICHI_DTYPES = {torch.float32: ti.f32, torch.float64: ti.f64}


def _flat(tensor: torch.Tensor) -> torch.Tensor:
    return tensor.contiguous().view(-1)


class MotionTransition(torch.autograd.Function):
    """belief_bar = T(actions) belief for (B, 4, H, W) float32 or float64 beliefs; backward is T^T."""

    @staticmethod
    def forward(ctx, belief, actions, pattern_index, stencils):
        belief = belief.contiguous()
        belief_bar = torch.empty_like(belief)
        height, width = belief.shape[-2:]
        transition(_flat(belief), actions, _flat(pattern_index), _flat(stencils), belief_bar.view(-1),
                   height, width, TAICHI_DTYPES[belief.dtype])
        ctx.save_for_backward(actions, pattern_index, stencils)
        return belief_bar

    @staticmethod
    def backward(ctx, grad_bar):
        actions, pattern_index, stencils = ctx.saved_tensors
        grad_bar = grad_bar.contiguous()
        grad_belief = torch.empty_like(grad_bar)
        height, width = grad_bar.shape[-2:]
        transition_adjoint(grad_bar.view(-1), actions, _flat(pattern_index), _flat(stencils), grad_belief.view(-1),
                           height, width, TAICHI_DTYPES[grad_bar.dtype])
        return grad_belief, None, None, None


def correct(belief_bar: torch.Tensor, likelihood: torch.Tensor, free: torch.Tensor) -> torch.Tensor:
    """(B, 4, H, W) Bel = Bel_bar * Lik / Z on free cells ((B, 1, H, W) bool `free`), with the fallbacks;
    differentiable in belief_bar and likelihood, never NaN.

    The likelihood is first divided by its own maximum (Bayes' rule does not see its scale): a
    likelihood of exp(k (cos - 1)) can be ~1e-35 everywhere, where Z and the gradient's 1 / Z^2
    would leave float32."""
    likelihood = likelihood * free
    peak = likelihood.detach().flatten(1).amax(dim=1).clamp_min(torch.finfo(likelihood.dtype).tiny)  # (B,)
    likelihood = likelihood / peak[:, None, None, None]
    product = belief_bar * likelihood
    dims = (1, 2, 3)
    total = product.sum(dims, keepdim=True)  # (B, 1, 1, 1)
    likelihood_total = likelihood.sum(dims, keepdim=True)
    prior = free.expand_as(belief_bar).to(belief_bar.dtype)
    prior_total = prior.sum(dims, keepdim=True)
    use_product = total > 0
    use_likelihood = ~use_product & (likelihood_total > 0)
    one = torch.ones_like(total)
    # Safe denominators: the branch not taken must not produce inf or NaN gradients.
    return torch.where(
        use_product, product / torch.where(use_product, total, one),
        torch.where(use_likelihood, likelihood / torch.where(use_likelihood, likelihood_total, one),
                    prior / prior_total.clamp_min(1)),
    )


class Filter3D:
    """Bayes filter on the (B, 4, H, W) belief of B worlds with the Maze3D motion model.

    After reset and every step, `belief_max` (B,) float32 and `belief_argmax` (B,)
    int64 (flat index into (4, H, W)) describe the returned belief.
    """

    def __init__(self, motion: MotionModel | None = None):
        self.motion = motion  # None: the env's own motion model, read at reset
        self.stencil: MotionStencil | None = None
        self.occupancy: torch.Tensor | None = None  # (B, H, W) uint8
        self.free: torch.Tensor | None = None  # (B, 1, H, W) bool
        self.belief_max: torch.Tensor | None = None
        self.belief_argmax: torch.Tensor | None = None
        self._prepared_motion: MotionModel | None = None

    def prepare(self, occupancy, motion: MotionModel | None = None) -> None:
        """Build the transition of (B, H, W) uint8 worlds (1 = wall); free if they are the ones prepared."""
        occupancy = torch.as_tensor(occupancy)
        if occupancy.dim() != 3 or occupancy.dtype != torch.uint8:
            raise AnlError(f"occupancy must be a (B, H, W) uint8 tensor, got {tuple(occupancy.shape)} {occupancy.dtype}")
        motion = motion or self.motion or MotionModel()
        if not bool((occupancy != WALL).flatten(1).any(1).all()):
            raise AnlError("every world needs at least one free cell")
        if (self.occupancy is not None and self.stencil is not None and motion == self._prepared_motion
                and self.occupancy.shape == occupancy.shape and torch.equal(self.occupancy, occupancy)):
            return
        self.occupancy = occupancy.contiguous().clone()
        self.free = (self.occupancy != WALL).unsqueeze(1)
        self.stencil = build_motion_stencil(self.occupancy.numpy(), motion)
        self._prepared_motion = motion

    def prior(self) -> torch.Tensor:
        """(B, 4, H, W) float32 uniform over free cells and orientations."""
        prior = self.free.expand(-1, NUM_ORIENTATIONS, -1, -1).float()
        return prior / prior.sum((1, 2, 3), keepdim=True)

    def reset(self, env, likelihood: torch.Tensor) -> torch.Tensor:
        """The uniform prior over env.maps' free states, corrected by the first likelihood."""
        self.prepare(env.maps, self.motion or MotionModel.of_env(env))
        return self.update(self.prior().to(likelihood.dtype), likelihood)

    def transition(self, belief: torch.Tensor, actions) -> torch.Tensor:
        """(B, 4, H, W) predicted belief, differentiable (MotionTransition)."""
        actions = self._actions(actions)
        return MotionTransition.apply(belief, actions, self.stencil.pattern_index, self.stencil.table(belief.dtype))

    def step(self, belief: torch.Tensor, actions, likelihood: torch.Tensor, env=None) -> torch.Tensor:
        """Transition by (B,) actions, then correction by the (B, 4, H, W) likelihood."""
        self._check(belief, "belief")
        self._check(likelihood, "likelihood")
        if torch.is_grad_enabled() and (likelihood.requires_grad or belief.requires_grad):
            new_belief = correct(self.transition(belief, actions), likelihood, self.free)
            self._record(new_belief)
            return new_belief
        return self.fused_step(belief, actions, likelihood)

    def predict(self, belief: torch.Tensor, actions) -> torch.Tensor:
        """The first half of `step`: (B, 4, H, W) the predicted belief."""
        self._check(belief, "belief")
        return self.transition(belief, actions)

    def update(self, belief_bar: torch.Tensor, likelihood: torch.Tensor) -> torch.Tensor:
        """The second half of `step`: the predicted belief corrected by the likelihood (float32 without a
        gradient: in one launch, `kernels.filter3d.correct_step`; else `correct`)."""
        self._check(likelihood, "likelihood")
        wants_grad = torch.is_grad_enabled() and (likelihood.requires_grad or belief_bar.requires_grad)
        if wants_grad or belief_bar.dtype != torch.float32 or likelihood.dtype != torch.float32:
            belief = correct(belief_bar, likelihood, self.free)
            self._record(belief)
            return belief
        belief_bar, likelihood = belief_bar.contiguous(), likelihood.contiguous()
        belief = torch.empty_like(belief_bar)
        batch = belief.shape[0]
        belief_max = torch.empty(batch, dtype=torch.float32)
        belief_argmax = torch.empty(batch, dtype=torch.int32)
        correct_step(belief_bar.view(-1), likelihood.view(-1), self.occupancy.view(-1), belief.view(-1), belief_max,
                     belief_argmax, batch, *belief.shape[-2:])
        self.belief_max, self.belief_argmax = belief_max, belief_argmax.long()
        return belief

    def fused_step(self, belief: torch.Tensor, actions, likelihood: torch.Tensor) -> torch.Tensor:
        """The step in one launch (float32, no grad)."""
        actions = self._actions(actions)
        belief, likelihood = belief.detach().float().contiguous(), likelihood.detach().float().contiguous()
        new_belief = torch.empty_like(belief)
        batch = belief.shape[0]
        belief_max = torch.empty(batch, dtype=torch.float32)
        belief_argmax = torch.empty(batch, dtype=torch.int32)
        height, width = belief.shape[-2:]
        filter_step(belief.view(-1), actions, self.stencil.incoming_index.view(-1), self.stencil.incoming.view(-1),
                    likelihood.view(-1), self.occupancy.view(-1), new_belief.view(-1),
                    belief_max, belief_argmax, height, width)
        self.belief_max, self.belief_argmax = belief_max, belief_argmax.long()
        return new_belief

    def _record(self, belief: torch.Tensor) -> None:
        flat = belief.detach().flatten(1)
        self.belief_argmax = flat.argmax(1)  # the first index of the max, as the fused kernel
        self.belief_max = flat.gather(1, self.belief_argmax[:, None])[:, 0].float()

    def _actions(self, actions) -> torch.Tensor:
        actions = torch.as_tensor(np.asarray(actions), dtype=torch.int32).reshape(-1).contiguous()
        if actions.shape[0] != self.occupancy.shape[0] or bool(((actions < 0) | (actions >= NUM_ACTIONS)).any()):
            raise AnlError(f"expected {self.occupancy.shape[0]} actions in 0..{NUM_ACTIONS - 1}")
        return actions

    def _check(self, tensor: torch.Tensor, name: str) -> None:
        if self.occupancy is None:
            raise AnlError("call reset() (or prepare()) before step()")
        expected = (self.occupancy.shape[0], NUM_ORIENTATIONS, *self.occupancy.shape[1:])
        if tuple(tensor.shape) != expected:
            raise AnlError(f"{name} must be {expected}, got {tuple(tensor.shape)}")
