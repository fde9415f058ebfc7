"""Load a generated model library and call it fast from numpy (no sympy here).

Calls go through CasADi's ``Function.buffer()`` on preallocated float64 arrays, which
costs ~1 us per call instead of the ~30-60 us of a ``Function(DM)`` call. A
``CompiledModel`` is therefore not thread-safe (one per thread or process); it pickles as
the path of its manifest, so process pools and dask workers reload it by path.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path

import casadi as ca
import numpy as np

from ..model.own_parameters import OwnParameter, base_of, baseline, is_own, lift, own_family
from ..model.parameters import (
    ParameterError,
    ParameterSet,
    ParameterSpec,
    did_you_mean,
    load_parameter_set,
    specs_of,
)


class LibraryError(RuntimeError):
    """The compiled library is missing, corrupted or does not match its manifest."""


class BufferedCall:
    """A CasADi function (e.g. a ``map`` of one over m points) bound to preallocated flat
    input and output arrays through its buffer: a call copies the inputs in (flattened) and
    returns the first output's flat array, reused by the next call (copy to keep it). No DM
    objects: their conversion to numpy goes through a Python list of every value."""

    def __init__(self, fun: ca.Function):
        self.fun = fun  # keep a reference: the buffer must not outlive the Function
        self.args = [np.zeros(fun.nnz_in(i)) for i in range(fun.n_in())]
        self.res = [np.zeros(fun.nnz_out(i)) for i in range(fun.n_out())]
        self.shapes = [fun.size_out(i) for i in range(fun.n_out())]
        self.buf, self.trigger = fun.buffer()
        for i, a in enumerate(self.args):
            self.buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self.buf.set_res(i, memoryview(r))

    def __call__(self, *inputs) -> np.ndarray:
        for a, v in zip(self.args, inputs, strict=False):
            a[:] = np.ravel(v)
        self.trigger()
        return self.res[0]


class CompiledModel:
    """A compiled model: f(x, p) and its derivatives as numpy functions.

    Shapes: x [n] (``state_names``), p [np] (``param_names``), SI units throughout.
    ``rhs`` -> [n]; ``jac_x`` -> [n, n]; ``jac_p`` -> [n, np];
    ``jac_xp`` -> [n, n, np] with ``[i, j, k] = d^2 f_i / dx_j dp_k``; ``jac_x_dir(x, p, d)``
    -> [n, n], the derivative of f_x along d; ``bilinear(x, p, u, v)`` and
    ``trilinear(x, p, u, v, w)`` -> [n], the multilinear derivatives B(u, v) and C(u, v, w)
    of f (complex arguments allowed); ``outputs`` -> [ny].
    """

    def __init__(self, entry):
        self.entry = entry
        self.name: str = entry.model
        self.hash: str = entry.hash
        #: the parameter family: the manifest's, or the model's own when it declares parameters
        self.family: str = own_family(entry.family, entry.model,
                                      [OwnParameter.from_dict(d) for d in entry.own_parameters])
        self.state_names: list[str] = list(entry.state_names)
        self.state_units: list[str] = list(entry.state_units)
        self.param_names: list[str] = list(entry.param_names)
        self.output_names: list[str] = list(entry.output_names)
        self.library_path = Path(entry.library)
        if not self.library_path.is_file():
            raise LibraryError(f"{self.name}: library {self.library_path} is missing; "
                               f"run `nlgshimmy regenerate --model {self.name}`")
        digest = hashlib.sha256(self.library_path.read_bytes()).hexdigest()
        if digest != entry.library_sha256:
            raise LibraryError(f"{self.name}: library {self.library_path} does not match its "
                               f"manifest (corrupted?); run `nlgshimmy regenerate --force`")
        if not entry.layout_ok():
            raise LibraryError(f"{self.name}: the manifest's order of states, parameters or outputs "
                               f"does not match its library {self.library_path.name} (edited, or "
                               f"written by an older version); run `nlgshimmy regenerate --model "
                               f"{self.name}`, which rewrites it from the equations")
        self._funs = {name: ca.external(name, str(self.library_path)) for name in entry.functions}
        self._calls = {name: BufferedCall(self._funs[name]) for name in entry.functions if name != "dae"}
        self.n_states = len(self.state_names)
        self.n_params = len(self.param_names)
        self._run_library: Path | None = None

    @property
    def run_library_path(self) -> Path:
        """The library the run routine is called in: the manifest's run library of the highest
        CPU level this machine supports (``codegen/targets.py``), intact by its SHA-256, else
        the baseline library. A library for a level the CPU lacks is never loaded."""
        if self._run_library is None:
            self._run_library = self._select_run_library()
        return self._run_library

    def _select_run_library(self) -> Path:
        from ..codegen import targets

        levels = sorted((lv for lv in getattr(self.entry, "targets", {}) or {}
                         if lv in targets.LEVELS and lv != targets.BASELINE),
                        key=targets.rank, reverse=True)
        for level in levels:
            if not targets.loadable(level, self.library_path):
                continue  # built for a CPU feature this machine lacks: refused
            rec = self.entry.targets[level]
            path = self.library_path.parent / rec["library"]
            if path.is_file() and hashlib.sha256(path.read_bytes()).hexdigest() == rec["sha256"]:
                return path
        return self.library_path

    @classmethod
    def from_manifest_entry(cls, entry) -> CompiledModel:
        return cls(entry)

    @classmethod
    def from_manifest(cls, path: str | Path) -> CompiledModel:
        from ..codegen.build import ManifestEntry  # json only: no sympy/casadi codegen import

        return cls(ManifestEntry.read(Path(path)))

    def __reduce__(self):
        return (CompiledModel.from_manifest, (str(self.library_path.parent / "manifest.json"),))

    def __repr__(self) -> str:
        return (f"CompiledModel({self.name!r}, hash={self.hash[:12]}, states={self.state_names}, "
                f"{self.n_params} params)")

    # --- numerics -----------------------------------------------------------------
    def rhs(self, t: float, x: Sequence[float], p: Sequence[float]) -> np.ndarray:
        """x_dot [state units / s] (a fresh array)."""
        return self._calls["f"](x, p).copy()

    def jac_x(self, x: Sequence[float], p: Sequence[float]) -> np.ndarray:
        c = self._calls["f_x"]
        return c(x, p).reshape(self.n_states, self.n_states, order="F").copy()

    def jac_p(self, x: Sequence[float], p: Sequence[float]) -> np.ndarray:
        c = self._calls["f_p"]
        return c(x, p).reshape(self.n_states, self.n_params, order="F").copy()

    def jac_xp(self, x: Sequence[float], p: Sequence[float]) -> np.ndarray:
        n, m = self.n_states, self.n_params
        flat = self._calls["f_xp"](x, p).reshape(n * n, m, order="F")
        return flat.reshape(n, n, m, order="F").copy()

    def jac_x_dir(self, x: Sequence[float], p: Sequence[float], d: Sequence[float]) -> np.ndarray:
        """Directional derivative of f_x along d: sum_k d^2 f / dx dx_k d_k -> [n, n]."""
        c = self._calls["f_xx_dir"]
        return c(x, p, d).reshape(self.n_states, self.n_states, order="F").copy()

    def _call(self, name: str):
        try:
            return self._calls[name]
        except KeyError:
            raise LibraryError(f"{self.name}: the library has no function {name!r} (built by an "
                               f"older nlgshimmy?); run `nlgshimmy regenerate --force`") from None

    def bilinear(self, x: Sequence[float], p: Sequence[float], u: Sequence[complex],
                 v: Sequence[complex]) -> np.ndarray:
        """B(u, v) = sum_jk d^2 f / dx_j dx_k u_j v_k [state units / s per unit of u, v].

        Exact (generated ``f_b``, forward AD twice). Complex u, v are expanded into real
        calls by bilinearity; the result is complex then.
        """
        c = self._call("f_b")
        u, v = np.asarray(u), np.asarray(v)
        if not (np.iscomplexobj(u) or np.iscomplexobj(v)):
            return c(x, p, u, v).copy()
        ur, ui, vr, vi = u.real, u.imag, v.real, v.imag
        re = c(x, p, ur, vr).copy() - c(x, p, ui, vi)
        im = c(x, p, ur, vi).copy() + c(x, p, ui, vr)
        return re + 1j * im

    def trilinear(self, x: Sequence[float], p: Sequence[float], u: Sequence[complex],
                  v: Sequence[complex], w: Sequence[complex]) -> np.ndarray:
        """C(u, v, w), the third multilinear derivative of f (generated ``f_c``).

        Complex arguments are expanded into (up to 8) real calls by trilinearity.
        """
        c = self._call("f_c")
        args = [np.asarray(a) for a in (u, v, w)]
        if not any(np.iscomplexobj(a) for a in args):
            return c(x, p, *args).copy()
        parts = [(a.real, a.imag) for a in args]
        out = np.zeros(self.n_states, dtype=complex)
        for iu, fu in ((0, 1), (1, 1j)):
            for iv, fv in ((0, 1), (1, 1j)):
                for iw, fw in ((0, 1), (1, 1j)):
                    a, b, cc = parts[0][iu], parts[1][iv], parts[2][iw]
                    if a.any() and b.any() and cc.any():
                        out += (fu * fv * fw) * c(x, p, a, b, cc)
        return out

    def outputs(self, x: Sequence[float], p: Sequence[float]) -> np.ndarray:
        return self._calls["out"](x, p).copy()

    def output_dict(self, x: Sequence[float], p: Sequence[float]) -> dict[str, float]:
        return dict(zip(self.output_names, self.outputs(x, p).tolist(), strict=True))

    def equilibrium_guess(self, p: Sequence[float]) -> np.ndarray:
        return self._calls["xeq"](p).copy()

    def casadi_function(self, name: str) -> ca.Function:
        """The underlying CasADi external (for integrators, maps): one of ``entry.functions``."""
        try:
            return self._funs[name]
        except KeyError:
            raise KeyError(f"{self.name} has no function {name!r}; has {list(self._funs)}") from None

    # --- parameters ---------------------------------------------------------------
    def default_parameters(self) -> ParameterSet:
        """The model's baseline set (with the baselines of the parameters it declares)."""
        return self.parameters()

    def parameters(self, source: str | None = None) -> ParameterSet:
        """The parameter set ``source`` (a built-in set name or a TOML file; None: the model's
        baseline set) for this model: a set of the base family of a model that declares
        parameters of its own is completed with their baselines, and its file may set them."""
        if source is None:
            if is_own(self.family):
                return baseline(self.family, self.entry.default_parameter_set)
            return load_parameter_set(self.entry.default_parameter_set)
        return load_parameter_set(source, family=self.family)

    def parameter_table(self, pset: ParameterSet | None = None) -> list[tuple[ParameterSpec, float]]:
        """(spec, value) of every parameter in the model's order (``param_names``), from
        ``pset`` (default: the baseline set): name, meaning, SI unit and valid range of each,
        built-in and declared alike (e.g. for a model description exported with the model)."""
        values = self.param_vector(pset)
        specs = specs_of(self.family)
        return [(specs[n], float(v)) for n, v in zip(self.param_names, values, strict=True)]

    def complete(self, pset: ParameterSet) -> ParameterSet:
        """``pset`` as a set of this model's family: a set of the base family of a model with
        parameters of its own gets their baselines; a set of another family is an error."""
        if pset.family != self.family:
            if not (is_own(self.family) and pset.family == base_of(self.family)):
                raise ParameterError(f"parameter set {pset.name!r} is for family {pset.family!r}, "
                                     f"model {self.name} needs {self.family!r}")
            pset = lift(pset, self.family)
        return pset

    def param_vector(self, pset: ParameterSet | None = None, **overrides: float) -> np.ndarray:
        """Validated parameter vector in this model's order (defaults + overrides)."""
        pset = self.complete(pset) if pset is not None else self.default_parameters()
        unused = sorted(set(overrides) - set(self.param_names))
        if unused:
            known = set(specs_of(self.family))
            bad = [u for u in unused if u not in known]
            what = "unknown parameter(s)" if bad else "parameter(s) not used by this model"
            raise ParameterError(f"{what} {unused} for model {self.name}"
                                 f"{did_you_mean(bad, self.param_names)}; it uses {self.param_names}")
        if overrides:
            pset = pset.with_values(**overrides)
        return np.array(pset.vector(self.param_names), dtype=float)

    def state_index(self, name: str) -> int:
        try:
            return self.state_names.index(name)
        except ValueError:
            raise KeyError(f"{self.name} has no state {name!r}; states: {self.state_names}") from None
