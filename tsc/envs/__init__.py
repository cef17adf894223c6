from tsc.envs.automata import SharedAutomataEnv

__all__ = ["SharedAutomataEnv"]
