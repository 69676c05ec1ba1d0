"""corpus-tools: Find-task dialogue annotations to a trained multimodal interaction manager.

Importing the package registers the Gymnasium environment (the convention of env packages):
`gymnasium.make("corpus_tools/FindTask-v0", simulator=FOLDER)` builds `FindTaskEnv` with a
fitted user simulator; the environment module itself is imported only when the env is made.
"""

__version__ = "0.1.0"

ENV_ID = "corpus_tools/FindTask-v0"


def _register() -> None:
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="corpus_tools.env.find_task:FindTaskEnv")


_register()
