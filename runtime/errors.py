"""The one exception type for failures a user can fix (bad file, wrong model, bad input).

Commands catch `HoeError`, print its message as one line and exit non-zero, with no traceback.
Anything else escaping is a bug and keeps its traceback.
"""


class HoeError(Exception):
    """An expected, user-fixable failure. The message says what was wrong and what to do."""
