"""HighwayLoop-v0 in Gymnasium's vector envs: the info entries a vector env keeps whole per env.

``gymnasium.make_vec("HighwayLoop-v0", num_envs=N, vectorization_mode="sync" | "async")`` and
``SyncVectorEnv`` / ``AsyncVectorEnv`` built from ``gym.make`` thunks merge the N per-env ``info``
dicts into one (``VectorEnv._add_info``): a key's value becomes an array over the envs (with a
``"_key"`` mask of the envs that had it), and a ``dict`` value is merged key by key, recursively.
The arrays' kind is chosen from the first env's value — numbers give a numeric array, a numpy
array an array of that shape stacked, anything else an object array.

That recursion cannot merge ``info["scene"]`` (a leader is a dict in one env and None in another)
nor ``info["trace"]`` (the ticks of a step: 50, fewer at an episode's end, none after a reset).
Both are therefore :class:`PerEnvDict` — a ``MutableMapping`` that behaves as the plain dict it
wraps (``info["scene"][-1]["leader"]["gap"]``, ``.get``, ``.items()``, ``==``, pickling) but is not a
``dict``, so the merge keeps it whole: ``infos["scene"][i]`` and ``infos["trace"][i]`` are env
``i``'s scene and trace, exactly what the single env returned. The rest merges as arrays over the
envs: ``infos["speed"]`` (float64, m/s), ``infos["action_mask"]`` (bool, (N, 5)),
``infos["rewards"]["progress"]``, ...; strings, behaviours and tuples as object arrays.

``min_ttc`` / ``min_tiv`` are a float or None (no conflict in that step): merged as float64 with
NaN for None when the first env had a float, as an object array otherwise;
``np.asarray(infos["min_ttc"], dtype=float)`` gives float64 with NaN for None in both cases.
``gymnasium.wrappers.vector.DictInfoToList`` turns the merged info back into N per-env dicts.
"""

from __future__ import annotations

from collections import UserDict
from typing import Any, Callable


class PerEnvDict(UserDict):
    """A dict-like ``info`` entry that a vector env keeps whole per env instead of merging it.

    Wraps ``data`` itself (no copy). Reads and writes like a dict; ``isinstance(x, dict)`` is
    False (``dict(x)`` gives the plain dict), which is what keeps Gymnasium's info merge from
    recursing into it. :meth:`later` makes one whose dict is built on first use (a training env
    whose learner never reads ``info["scene"]`` does not pay for it); copies and pickles hold
    the built dict.
    """

    def __init__(self, data: dict[Any, Any] | None = None) -> None:
        self._data = {} if data is None else data
        self._build: Callable[[], dict] | None = None

    @classmethod
    def later(cls, build: Callable[[], dict[Any, Any]]) -> "PerEnvDict":
        """The entry of the dict ``build()`` returns, called when the entry is first read."""
        entry = cls.__new__(cls)
        entry._data, entry._build = None, build
        return entry

    @property
    def data(self) -> dict[Any, Any]:
        if self._build is not None:
            self._data, self._build = self._build(), None
        return self._data

    @data.setter
    def data(self, value: dict[Any, Any]) -> None:
        self._data, self._build = value, None

    def __reduce__(self):
        return type(self), (self.data,)
