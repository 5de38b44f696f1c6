"""Errors a user can cause. The CLI prints their message on one line and exits 1."""


class SgmorphError(Exception):
    """Base class of every error with a message a user can act on."""


class SpecError(SgmorphError):
    """A family (morphology spec) file is malformed."""


class DesignError(SgmorphError):
    """A design vector has the wrong length or values outside the design space."""


class UnknownMorphologyError(SgmorphError):
    """A family or morphology id that is not known."""


class StoreError(SgmorphError):
    """The experience store cannot do what was asked (bad data, bad query, damaged files)."""


class ImportDataError(SgmorphError):
    """A lab recording or its mapping file cannot be imported (names the file, place and field)."""


class AdvisorError(SgmorphError):
    """The design advisor cannot do what was asked (no generalist, no start states, a bad --fix)."""


class VerifyError(SgmorphError):
    """A check cannot start: no proposal set, a bad budget, nothing to compare."""
