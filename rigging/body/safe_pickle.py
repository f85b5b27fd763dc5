"""Restricted unpickling: model files are data, never code.

``pickle`` resolves every global a file names and may call it; a hostile file can run anything. These
unpicklers resolve only the globals on an explicit allow-list and refuse everything else before it is
imported, so a payload naming ``os.system`` (or any unknown callable) never runs.
"""

import io
import pickle

from ...errors import ModelError


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler whose ``find_class`` admits only ``allowed[(module, name)]``.

    ``allowed`` maps (module, qualified name) to the object to hand back; the object need not be the
    original class (a chumpy array can be mapped to a small stand-in that keeps only its data).
    """

    def __init__(self, file, allowed, what="model file", **kwargs):
        super().__init__(file, **kwargs)
        self._allowed = allowed
        self._what = what

    def find_class(self, module, name):
        try:
            return self._allowed[(module, name)]
        except KeyError:
            raise ModelError(
                f"The {self._what} refers to '{module}.{name}', which a model file has no reason to "
                "contain; it was not loaded (the file may be damaged or malicious)."
            ) from None

    def persistent_load(self, pid):  # only the loaders that expect persistent ids override this
        raise ModelError(f"The {self._what} holds an unexpected persistent reference; it was not loaded.")


def restricted_loads(data, allowed, what="model file", **kwargs):
    """Unpickle ``data`` (bytes) with only ``allowed`` globals; pickle errors become ModelError."""
    try:
        return RestrictedUnpickler(io.BytesIO(data), allowed, what, **kwargs).load()
    except ModelError:
        raise
    except Exception as err:  # truncated or garbled pickles raise a zoo of types
        raise ModelError(f"The {what} is not a readable pickle ({type(err).__name__}: {err}).") from None
