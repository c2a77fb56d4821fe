"""What every service shares. Importing the package registers the household environment
with gymnasium (``ENV_ID``); the environment module itself, and with it minigrid and pygame,
is only imported when an environment is made."""

from gymnasium.envs.registration import register, registry

ENV_ID = "tscl/Household-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="common.env.household:HouseholdEnv")
