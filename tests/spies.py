"""Policies for tests that record what the runner shows them."""

from dpl_aug_env.policies.factory import make_policy


class PixelSpy:
    """Records the frames it is shown; acts and plans like the demonstrator."""

    def __init__(self, env, seed):
        self.inner = make_policy("expert", env, seed=seed)
        self.frames = []

    def reset(self, seed=None):
        """Reset the demonstrator and forget the frames."""
        self.inner.reset(seed=seed)
        self.frames = []

    def act(self, obs):
        """Keep the frame, act like the demonstrator."""
        self.frames.append(obs["pixels"].copy())
        return self.inner.act(obs)

    def reference(self, obs, horizon, advance=False):
        """Keep the frame; the demonstrator's next ``horizon`` waypoints."""
        self.frames.append(obs["pixels"].copy())
        return self.inner.reference(obs, horizon, advance=advance)
