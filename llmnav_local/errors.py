"""Error hierarchy, split by whose fault it is.

- `UserError`: bad input from the person (missing model file, bad scene file, unknown object).
  The CLI prints its message and exits 1, no traceback.
- `ToolError`: a tool call the model made that cannot be carried out (bad value, unreachable
  goal). The agent loop turns it into an observation the model reads and can fix.
Anything else is our bug and is allowed to raise.
"""


class LlmnavError(Exception):
    """Base class of every error this package raises on purpose."""


class UserError(LlmnavError):
    """Bad input from the person running the program."""


class SceneError(UserError):
    """A scene file that does not follow the schema."""


class ModelError(UserError):
    """A model that cannot be found or loaded."""


class ToolError(LlmnavError):
    """A tool call that failed; its message tells the model what to change."""
