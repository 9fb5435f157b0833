"""The JAX runtime of the compiled path (extra ``lieflow[jax]``): set-up, jit, caches.

Nothing here integrates; :mod:`lieflow.compiled` and :mod:`lieflow.ensemble` build
their loops on it.

Precision. lieflow never changes JAX's configuration behind the user's back; the three
exceptions, each documented here with its opt-out, are the number of CPU devices
(:func:`load`), one XLA option for compiled loops and the compile cache directory. With
JAX's default (x64 off) the compiled path computes in float32, and the solvers say so in
their message; for float64, and agreement with the NumPy path to round-off, turn x64 on
*before creating any JAX array*: ``jax.config.update("jax_enable_x64", True)``, the
environment variable ``JAX_ENABLE_X64=1``, or :func:`setup` (which does the former).
Inputs are cast to JAX's default float dtype (:func:`float_array`). The small-angle switch
points of :mod:`lieflow.groups.coefficients` are tuned for float64 but both branches stay
accurate to float32 round-off (measured accuracies: ``benchmarks/README.md``).

Compiler options. On the CPU, the solvers' top-level compiled functions are compiled
with XLA's older loop emitters (:data:`CPU_OPTIONS`), faster for the many small
elementwise kernels of a Lie group step (figures in ``benchmarks/README.md``). JAX takes
compiler options only for a jit called outside any trace, so :func:`lieflow.integrate`,
which may run inside the user's own ``jit``, keeps JAX's defaults.

Compiled loops. XLA reads ``XLA_FLAGS`` once, when its CPU backend starts; before
that, :func:`load` adds one option (:data:`LOOP_FLAG`) that lets XLA compile each
solver's loop into one function instead of dispatching its kernels one by one, about
three times faster per step for one trajectory (figures at :data:`LOOP_FLAG`). It changes
how XLA compiles, never what it computes; it applies to every loop in the process, and
``LIEFLOW_XLA_LOOPS=0`` or backend options of your own in ``XLA_FLAGS`` turn it off.

Compile cache. A second process running the same
solver should not compile it again, and JAX's persistent compilation cache, which does
this, is a process-wide setting: there is no per-function cache directory. So when
lieflow first loads JAX it points ``jax_compilation_cache_dir`` at a per-user directory,
``$XDG_CACHE_HOME/lieflow/jax`` (``~/.cache/lieflow/jax`` without ``XDG_CACHE_HOME``),
*only if the user has configured no cache directory* (a directory set by
``JAX_COMPILATION_CACHE_DIR`` or ``jax.config.update`` is left as it is and used). Other
functions the user compiles in that process may then be cached there too, under JAX's
own thresholds. lieflow's solvers compile in well under JAX's default one-second
threshold for writing an entry, so while one of them is called the thresholds are
lowered for that call and that thread only (a thread-local JAX config context), not
globally. Opt out with the environment variable ``LIEFLOW_JAX_CACHE=0`` (set before
lieflow loads JAX; ``LIEFLOW_JAX_CACHE=/some/dir`` chooses the directory instead), or
with :func:`compile_cache` (``compile_cache(False)`` undoes what lieflow set, never the
user's own setting). The cache holds executables JAX will run: keep it private to you.
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np

from .actions import Action
from .groups import coefficients
from .methods import System
from .validation import traced, traced_call_error

_modules = []

#: The environment variable that sets how many CPU devices :func:`load` asks JAX for
#: (``LIEFLOW_CPU_DEVICES=1``: one, JAX's own default); unset, one per core.
CPU_DEVICES_ENV = "LIEFLOW_CPU_DEVICES"


def load(cpu_devices=None):
    """The ``jax`` module, imported once; its configuration is left as the user set it,
    except for the number of CPU devices, which only a first call can set.

    JAX runs a CPU as one device on one core, and :func:`lieflow.solve_ensemble` splits
    its trajectories over the devices: so that an ensemble uses every core without the
    user knowing an XLA flag, the first call asks for ``cpu_devices`` CPU devices (default:
    the environment variable :data:`CPU_DEVICES_ENV`, else one per core of
    ``os.sched_getaffinity``). It does not when the user chose already (``XLA_FLAGS`` with
    ``--xla_force_host_platform_device_count``, or ``jax_num_cpu_devices`` set), or when
    JAX's backends started before lieflow loaded it: then :func:`cpu_devices_note` says
    so, and so does a ``RuntimeWarning`` the first time an ensemble that would use every
    core runs (:func:`warn_devices_once`).
    """
    if not _modules:
        try:
            import jax
        except ImportError as err:  # pragma: no cover - exercised only without the extra
            raise ImportError("the compiled path needs JAX: pip install 'lieflow[jax]' "
                              "(or pip install jax)") from err
        _modules.append(jax)
        ask_compiled_loops()
        _ask_cpu_devices(jax, cpu_devices)
        _default_cache(jax)
    return _modules[0]


_device_notes = {"note": "", "warned": False}  # why JAX has fewer devices than cores

#: The environment variable that keeps XLA's own while-loop setting (``0``, ``off``,
#: ``false``, ``no``) instead of :data:`LOOP_FLAG`.
LOOPS_ENV = "LIEFLOW_XLA_LOOPS"

#: XLA:CPU compiles a ``while`` loop into one function only when an iteration touches
#: fewer than ``xla_cpu_small_while_loop_byte_threshold`` bytes (1024 by default); above
#: that, every kernel of every iteration goes through the runtime's dispatch, about 40-80
#: ns each (JAX issue 26145). A solver's loop always touches more: it reads its time grid,
#: and the IMU's inputs or the states it stores. So lieflow raises the threshold. Measured
#: on Example 23 (one trajectory, 10^4 steps; JAX 0.10, ``benchmarks/compiled.py``): rkmk4
#: 1.76 -> 0.60 us per step, rk4 1.48 -> 0.40, a bare loop of 4 field calls 0.66 -> 0.37;
#: the IMU hour (720k steps, rkmk4) 1.5 -> 0.58 s; the same numbers bit for bit and the same
#: compile times to 10%.
LOOP_FLAG = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1000000000000"


def ask_compiled_loops():
    """Add :data:`LOOP_FLAG` to ``XLA_FLAGS``, which XLA reads when its CPU backend starts
    (JAX's first computation), unless :data:`LOOPS_ENV` says off or ``XLA_FLAGS`` already
    passes backend options of the user's (``--xla_backend_extra_options``), which win.
    Called by :func:`load`; where JAX computed before lieflow loaded it, the setting
    takes effect only if the user exports it themselves."""
    if os.environ.get(LOOPS_ENV, "").strip().lower() in _OFF:
        return
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_backend_extra_options" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {LOOP_FLAG}".strip()


def _ask_cpu_devices(jax, count):
    """Set ``jax_num_cpu_devices`` to ``count`` (see :func:`load`) where it still can be."""
    if count is None:
        count = int(os.environ.get(CPU_DEVICES_ENV, 0)) or len(os.sched_getaffinity(0))
    chosen = ("xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", "")
              or getattr(jax.config, "jax_num_cpu_devices", -1) != -1)
    if chosen or count <= 1:
        return
    try:
        jax.config.update("jax_num_cpu_devices", int(count))
    except (RuntimeError, AttributeError) as err:  # backends already started; or an old JAX
        _device_notes["note"] = (
            f"JAX started before lieflow could ask for {count} CPU devices, so it runs on "
            f"{len(jax.local_devices())} ({type(err).__name__}); import lieflow's compiled path "
            f"first, or set XLA_FLAGS=--xla_force_host_platform_device_count={count} before "
            f"starting Python ({CPU_DEVICES_ENV}=1 silences this)")


def warn_devices_once():
    """A ``RuntimeWarning`` with :func:`cpu_devices_note`, the first time an ensemble that
    would use every core finds JAX on fewer devices (one trajectory never needs more)."""
    if _device_notes["note"] and not _device_notes["warned"]:
        _device_notes["warned"] = True
        warnings.warn(_device_notes["note"], RuntimeWarning, stacklevel=4)


def cpu_devices_note() -> str:
    """Why JAX runs on fewer CPU devices than cores, or ``""`` (see :func:`load`)."""
    return _device_notes["note"]


def setup(x64=True):
    """Import JAX and, with ``x64``, turn on float64 (``jax_enable_x64``): call it before
    creating JAX arrays, since arrays made before keep float32. Returns the ``jax`` module."""
    jax = load()
    if x64:
        jax.config.update("jax_enable_x64", True)
    return jax


# --- the persistent compile cache --------------------------------------------------

#: The environment variable of lieflow's compile cache: ``0`` (or ``off``, ``false``,
#: ``no``) turns it off, a path chooses its directory, unset or ``1`` the default one.
CACHE_ENV = "LIEFLOW_JAX_CACHE"
_OFF = ("0", "off", "false", "no")
_cache = {"dir": None, "scoped": False}  # the directory lieflow set; thresholds scoped


def default_cache_dir() -> str:
    """The per-user directory of lieflow's compile cache: ``$XDG_CACHE_HOME/lieflow/jax``,
    or ``~/.cache/lieflow/jax`` when ``XDG_CACHE_HOME`` is unset."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "lieflow", "jax")


def _default_cache(jax):
    """At lieflow's first load of JAX: the cache of :envvar:`LIEFLOW_JAX_CACHE`, unless it
    says off or the user has configured a cache directory of their own."""
    setting = os.environ.get(CACHE_ENV, "").strip()
    if setting.lower() in _OFF:
        return
    _cache["scoped"] = True
    if jax.config.jax_compilation_cache_dir is None:
        _set_cache_dir(jax, setting if setting not in ("", "1") else default_cache_dir())


def _set_cache_dir(jax, directory):
    from jax.experimental.compilation_cache import compilation_cache

    jax.config.update("jax_compilation_cache_dir", directory)
    compilation_cache.reset_cache()  # JAX reads the directory once, at its first use
    _cache["dir"] = directory


def compile_cache(directory=True):
    """Turn lieflow's persistent compile cache on, move it, or turn it off.

    Parameters
    ----------
    directory : bool or str or os.PathLike
        True: the default directory (:func:`default_cache_dir`); a path: that directory;
        False or None: off, i.e. JAX's cache directory is set back to None if lieflow set
        it (a directory the user configured is left alone) and lieflow's solvers compile
        under JAX's own thresholds.

    Returns
    -------
    str or None
        The directory JAX's persistent cache now uses, None when none.

    Notes
    -----
    This sets JAX's process-wide ``jax_compilation_cache_dir`` (see the module's notes);
    it takes effect for functions compiled after the call.
    """
    jax = load()
    if directory is None or directory is False:
        if _cache["dir"] is not None and jax.config.jax_compilation_cache_dir == _cache["dir"]:
            _set_cache_dir(jax, None)
        _cache["dir"], _cache["scoped"] = None, False
    else:
        _set_cache_dir(jax, default_cache_dir() if directory is True else os.fspath(directory))
        _cache["scoped"] = True
    return jax.config.jax_compilation_cache_dir


def _thresholds():
    """JAX's thread-local contexts of the minimum compile time and the minimum entry size
    of a cache entry, or ``()`` where this JAX lacks them."""
    from jax._src import config  # the public jax.config has no context managers for these

    states = (getattr(config, "persistent_cache_min_compile_time_secs", None),
              getattr(config, "persistent_cache_min_entry_size_bytes", None))
    return () if None in states else states


class CachedCompile:
    """A jitted function whose calls, and so its compiles, run with no minimum compile time
    and no minimum size for a cache entry (in the calling thread only), so that lieflow's
    solvers are written to the compile cache; every other attribute (``lower``, ...) is the
    jitted function's."""

    def __init__(self, jitted):
        self.jitted = jitted
        self.thresholds = _thresholds()

    def __call__(self, *args, **kwargs):
        try:
            if not (_cache["scoped"] and self.thresholds):
                return self.jitted(*args, **kwargs)
            min_time, min_size = self.thresholds
            with min_time(0.0), min_size(-1):  # -1: no minimum, and JAX may not override it
                return self.jitted(*args, **kwargs)
        except ValueError as err:
            # a solver's loop (compiled with compiler options) traced inside the user's jit,
            # grad or vmap through a generator that closes over their tracers: the
            # arguments, checked before, are concrete, and JAX speaks of compiler options
            if "compiler_options" in str(err) and "top-level" in str(err):
                raise traced_call_error() from None
            raise

    def __getattr__(self, name):
        if name == "jitted":  # not yet set (e.g. while unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.jitted, name)


#: Said in a result's message when the compiled path ran in float32.
FLOAT32_NOTE = (" (in float32: JAX's x64 is off; for float64 call "
                "jax.config.update('jax_enable_x64', True) before creating any JAX array)")


def precision_note(y) -> str:
    """:data:`FLOAT32_NOTE` when ``y`` is float32, else ``""``."""
    return FLOAT32_NOTE if str(y.dtype) == "float32" else ""


#: XLA CPU options for lieflow's top-level compiled functions: the older loop emitters
#: instead of the MLIR fusion emitters of JAX 0.5+ (about 20% faster here).
CPU_OPTIONS = {"xla_cpu_use_fusion_emitters": False}
_compiler_options = []


def jit(fn, top_level=True):
    """``jax.jit(fn)`` with :data:`CPU_OPTIONS` when JAX runs on the CPU and accepts them
    (checked once), as a :class:`CachedCompile` (written to the compile cache). ``top_level=False`` for a function that may run inside the user's
    ``jit``, ``vmap`` or ``grad``, where JAX refuses compiler options."""
    jax = load()
    if not top_level:
        return CachedCompile(jax.jit(fn))
    if not _compiler_options:
        options = None
        if jax.default_backend() == "cpu":
            try:
                jax.jit(lambda x: x + 1.0, compiler_options=CPU_OPTIONS)(1.0)
                options = CPU_OPTIONS
            except Exception:  # pragma: no cover - an XLA that dropped the option
                options = None
        _compiler_options.append(options)
    return CachedCompile(jax.jit(fn, compiler_options=_compiler_options[0]))


def device_array(x):
    """``jax.numpy.asarray(x)``, but host data (a NumPy array, a Python number) goes
    through ``jax.device_put``: in JAX 0.10 ``jnp.asarray`` of a NumPy array compiles a
    small copy kernel for every new shape, 10-40 ms each (measured), and the time grid of
    a fixed-step solve, or the steps of an adaptive one, have a new length at nearly every
    call. The dtype is canonicalised the same way (float64 with x64 on, else float32)."""
    jax = load()
    if type(x) is np.ndarray or type(x) in (float, int):
        return jax.device_put(np.asarray(x))
    return jax.numpy.asarray(x)


def float_array(y):
    """``y`` as a JAX array of JAX's default float dtype (float64 with x64 on)."""
    jnp = load().numpy
    y = device_array(y)
    dtype = jnp.result_type(float)
    return y if y.dtype == dtype else y.astype(dtype)


_CACHE: dict = {}
_CACHE_SIZE = 256


def cached(build, *key):
    """``build(*key)``, memoised on ``key`` (everything static of a compiled function).

    Actions in ``key`` are keyed by their type and group, so that
    ``lf.LeftAction(lf.SO3)`` written anew at each call finds the compiled function; an
    unhashable key (e.g. a ``functools.partial`` of an array) is built afresh each call.
    """
    name = _cache_key(build, key)
    try:
        hit = _CACHE.get(name)
    except TypeError:  # unhashable
        return build(*key)
    if hit is None:
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        hit = _CACHE[name] = build(*key)
    return hit


def _cache_key(build, key):
    """What :func:`cached` keys ``build(*key)`` by: actions by their type and group."""
    return (build.__name__,) + tuple((type(k), k.group) if isinstance(k, Action) else k
                                     for k in key)


_FULL_ONLY: set = set()  # keys of compiled functions whose series-only run needed the full one


def speculate(build, key, call, ok, series=True):
    """``call(f)`` with ``f = cached(build, *key, True)``, the compiled function traced
    under :func:`lieflow.groups.coefficients.series_only`; when ``ok`` of its result is
    false, ``call`` of the full one, ``cached(build, *key, False)``, whose result is
    returned (and which that ``key`` uses from then on). ``series=False``: the full one
    alone.

    ``build(*key, series)`` must trace its steps within ``series_only(series)``, and
    ``ok(result)`` say (on the host) whether every state of the result is finite. For
    fixed steps of methods whose stage values each pass through ``dexpinv`` of their own
    stage's increment (:func:`lieflow.compiled.speculates`): every angle of lieflow's
    kernels below :data:`~lieflow.groups.coefficients.SERIES_BOUND2` gives the full
    kernels' numbers (to round-off: see ``series_only``; the generator runs the full
    kernels), and an angle at or above it makes a NaN in that stage's value, whatever the
    generator makes of the NaN stage point (every coefficient of the angle is NaN, those
    of ``dexpinv`` too), and so in the new state: a finite result is the full result. A
    run that fails anyway (a generator that returns NaN) costs a second one, once per
    key. Adaptive steps would reject a NaN step and shrink it instead: they always run
    the full kernels. A result that is a tracer (a generator closing over the caller's
    tracer) cannot be checked: the full one runs.
    """
    if not series:
        return call(cached(build, *key, False))
    name = _cache_key(build, key)
    try:
        known_full = name in _FULL_ONLY
    except TypeError:  # unhashable: built afresh each call by cached, never remembered
        known_full, name = False, None
    if not known_full:
        out = call(cached(build, *key, True))
        if traced(out):  # inside the user's trace after all (a generator closing over a
            return call(cached(build, *key, False))  # tracer): nothing can be checked
        if ok(out):
            return out
        if name is not None:
            if len(_FULL_ONLY) >= _CACHE_SIZE:
                _FULL_ONLY.clear()
            _FULL_ONLY.add(name)
    return call(cached(build, *key, False))


def _not_traceable_errors():
    jax = load()
    return (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError,
            jax.errors.TracerBoolConversionError, jax.errors.TracerIntegerConversionError)


class JaxSystem(System):
    """A :class:`~lieflow.methods.System` whose generator JAX can trace.

    ``f`` calls the generator directly (no ``np.asarray``) and checks only the shape,
    which is static; ``nfev`` counts calls at trace time.
    """

    def __init__(self, generator, action, *args, **kwargs):
        group = action.group
        if not group.traceable:
            raise TypeError(
                f"{group.name} runs on the NumPy path only (its exp and log are SciPy's expm "
                "and logm, which JAX cannot trace): use backend='numpy', or a group with "
                "closed forms (lf.SO3, lf.SE3, lf.SE23, lf.S3, lf.SO2, lf.SE2, lf.Rn and "
                "their products) for the compiled path")
        super().__init__(generator, action, *args, **kwargs)

    def f(self, t, y):
        jnp = load().numpy
        self.nfev += 1
        try:
            # the user's own uses of lieflow's groups get the full kernels: they are not
            # lieflow's step, whose NaN rule (speculate) they need not follow
            with coefficients.series_only(False):
                xi = jnp.asarray(self.evaluate(t, y))
        except _not_traceable_errors() as err:
            raise TypeError(
                "the generator is not traceable by JAX, which the compiled path (backend='jax', "
                "lf.integrate, lf.solve_ensemble(backend='jax')) needs: write it with jax.numpy "
                "(import jax.numpy as jnp; jnp.sin, jnp.stack, ...) instead of numpy, and use "
                "jnp.where or jax.lax.cond instead of Python 'if' on values. JAX said: "
                f"{type(err).__name__}: {str(err).splitlines()[0]}") from err
        if xi.shape != self.xi_shape:
            if xi.size == math.prod(self.xi_shape) and xi.ndim <= 1:
                return xi.reshape(self.xi_shape)
            raise ValueError(f"generator returned shape {xi.shape}; {self.group.name} needs "
                             f"algebra vectors of shape {self.xi_shape}")
        return xi
