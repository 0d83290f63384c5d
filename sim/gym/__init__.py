"""The gym wing: the testbed as a Gymnasium environment (the `gym` extra), for controllers that learn.

    import gymnasium
    import sim.gym  # registers diffbot/FollowPath-v0
    env = gymnasium.make("diffbot/FollowPath-v0", scenario="paper")

or, with nothing imported first, `gymnasium.make("sim.gym:diffbot/FollowPath-v0", scenario="paper")`.
(Gymnasium 1.x has no plug-in entry points: an environment registers when its module is imported.)
"""

try:
    import gymnasium
except ImportError as error:  # the optional extra
    raise ImportError(f"the Gymnasium environment needs the gym extra ({error}): pip install -e '.[gym]'") from None

from sim.gym.env import ENV_ID, FollowPathEnv

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="sim.gym.env:FollowPathEnv")

__all__ = ["ENV_ID", "FollowPathEnv"]
