"""One tree of errors, so callers can catch rtctl's own failures without catching everything."""


class RtctlError(Exception):
    """Base of every error rtctl raises on purpose."""


class ConfigError(RtctlError, ValueError):
    """A configuration value is missing, of the wrong type or out of range.

    The message is one line: the dotted key, what was expected and what was found.
    """

    def __init__(self, key: str, expected: str, found: object) -> None:
        self.key = key
        self.expected = expected
        self.found = found
        super().__init__(f"config: {key}: expected {expected}, found {excerpt(found)}")


FOUND_CHARS = 60  # of what was found, at most: the line names it, it does not reprint a file


def excerpt(found: object) -> str:
    """What was found, as the error shows it: its repr on one line, cut short when long."""
    text = " ".join(repr(found).split())
    if len(text) <= FOUND_CHARS:
        return text
    return f"{text[: FOUND_CHARS - 1]}… ({len(text)} characters)"


class Described(str):
    """A `found` that is a description rather than a value: shown as it is, without quotes."""

    def __repr__(self) -> str:
        return str(self)


class UnknownKeyError(ConfigError):
    """A key the schema does not have, usually a typo."""

    def __init__(self, key: str, known: list[str], suggestion: str | None) -> None:
        self.key = key
        self.expected = "one of " + ", ".join(known)
        self.found = key.rsplit(".", 1)[-1]
        hint = f" (did you mean {suggestion}?)" if suggestion else ""
        ValueError.__init__(
            self, f"config: {key}: unknown key{hint}; known keys: " + ", ".join(known)
        )


class ConfigFileError(RtctlError, ValueError):
    """A configuration file cannot be read or is not valid YAML."""


class ProtocolError(RtctlError):
    """The DBC does not describe the messages and signals the protocol needs."""


class HardwareError(RtctlError):
    """Hardware could not be configured or was used outside its lifecycle."""


class RecorderError(RtctlError):
    """The recorder cannot write where it was told to."""
