"""The ground tools' user error, in a module of its own so that every subcommand (and
``python -m gcs_tools.cli``, whose module is ``__main__``) raises the one class."""


class UserError(Exception):
    """A mistake the user can fix: printed as one line by the ``quadsitl`` CLI, exit status 2."""
