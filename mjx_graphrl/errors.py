"""The one error type for bad user input, raised before anything is traced or compiled."""


class ConfigError(ValueError):
  """A bad name or value in a config: its message is one line meant for the user."""
