"""What generated code may name: the one allowlist the static check and the loader share.

The static check (:mod:`~lesr_torchrl.codegen.static`) refuses what the restricted
compiler (:mod:`~lesr_torchrl.codegen.compiler`) and the loader
(:mod:`~lesr_torchrl.codegen.sandbox`) would refuse, in its own words; both read the
names from here, so the two cannot drift apart. Also here: the filename compiled code
carries, and the translation of a code line into the answer's line (both the checker
and the validating child name lines in their reasons). Light module (no numpy).
"""

from __future__ import annotations

import ast
import math

__all__ = [
    "ALLOWED_MODULES",
    "AVAILABLE_NAMES",
    "BUILTIN_FUNCTIONS",
    "BUILTIN_NAMES",
    "EXCEPTIONS",
    "GENERATED_FILENAME",
    "MODULE_STATEMENTS",
    "NUMPY_ALLOWED",
    "REQUIRED_FUNCTIONS",
    "allowed_names",
    "answer_line",
    "is_dunder_all",
]

# The filename given to compiled generated code; tracebacks use it to find the line.
GENERATED_FILENAME = "<generated>"

REQUIRED_FUNCTIONS = ("revise_state", "intrinsic_reward")

# The modules generated code may import (``numpy.linalg``/``numpy.fft`` as parts of numpy).
ALLOWED_MODULES = ("numpy", "math", "numpy.linalg", "numpy.fft", "typing")

NUMPY_ALLOWED = frozenset(
    """
    pi e inf nan newaxis euler_gamma
    ndarray dtype generic number integer floating float64 float32 float16 double
    int64 int32 int16 int8 uint8 int_ intc bool_ complex128
    array asarray asanyarray ascontiguousarray copy zeros zeros_like ones ones_like
    empty empty_like full full_like arange linspace logspace geomspace eye identity
    diag diagflat tri tril triu meshgrid vander
    concatenate stack hstack vstack dstack column_stack append insert delete reshape
    ravel squeeze expand_dims atleast_1d atleast_2d atleast_3d transpose swapaxes
    moveaxis flip fliplr flipud roll rot90 tile repeat split array_split hsplit vsplit
    broadcast_to broadcast_arrays pad sort argsort unique take take_along_axis where
    select choose extract compress nonzero flatnonzero argwhere searchsorted digitize
    histogram bincount resize trim_zeros partition argpartition lexsort
    abs absolute fabs sign sqrt cbrt square exp exp2 expm1 log log2 log10 log1p
    sin cos tan arcsin arccos arctan arctan2 sinh cosh tanh arcsinh arccosh arctanh
    hypot degrees radians deg2rad rad2deg unwrap floor ceil trunc rint round around
    fix clip maximum minimum fmax fmin mod fmod remainder divmod power float_power
    add subtract multiply divide true_divide floor_divide negative positive reciprocal
    sum nansum prod nanprod cumsum cumprod diff ediff1d gradient mean nanmean median
    nanmedian average std nanstd var nanvar min max amin amax nanmin nanmax ptp
    argmin argmax nanargmin nanargmax percentile quantile nanpercentile nanquantile
    dot vdot inner outer matmul cross tensordot einsum kron trace convolve correlate
    interp polyfit polyval isnan isinf isfinite isclose allclose array_equal
    nan_to_num logical_and logical_or logical_not logical_xor all any greater less
    equal not_equal greater_equal less_equal heaviside sinc count_nonzero cov
    corrcoef real imag conj conjugate angle signbit copysign errstate vectorize
    apply_along_axis shape size ndim result_type finfo iinfo issubdtype isscalar
    trapezoid cumulative_sum cumulative_prod unravel_index ravel_multi_index indices
    uint16 uint32 uint64 complex64 array_equiv histogram2d diag_indices triu_indices
    tril_indices logaddexp logaddexp2 frexp ldexp isposinf isneginf roots r_ c_ s_
    mgrid ogrid index_exp
    linalg fft
    """.split()
)

_LINALG_ALLOWED = frozenset(
    """
    norm det inv pinv eig eigh eigvals eigvalsh svd qr solve lstsq matrix_rank cond
    cholesky matrix_power slogdet multi_dot cross vector_norm matrix_norm LinAlgError
    """.split()
)

_FFT_ALLOWED = frozenset(
    "fft ifft rfft irfft fft2 ifft2 rfft2 irfft2 fftn ifftn rfftn irfftn fftfreq "
    "rfftfreq fftshift ifftshift".split()
)

_MATH_ALLOWED = frozenset(n for n in dir(math) if not n.startswith("_"))

_TYPING_ALLOWED = frozenset("Any Dict List Optional Sequence Tuple Union Iterable Callable".split())

EXCEPTIONS = (
    Exception,
    ValueError,
    TypeError,
    ZeroDivisionError,
    ArithmeticError,
    FloatingPointError,
    OverflowError,
    IndexError,
    KeyError,
    LookupError,
    RuntimeError,
    NotImplementedError,
    AssertionError,
    AttributeError,
    StopIteration,
    RecursionError,
)

BUILTIN_FUNCTIONS = (
    abs,
    all,
    any,
    bool,
    callable,
    chr,
    complex,
    dict,
    divmod,
    enumerate,
    filter,
    float,
    frozenset,
    int,
    isinstance,
    iter,
    len,
    list,
    map,
    max,
    min,
    next,
    ord,
    pow,
    range,
    repr,
    reversed,
    round,
    set,
    slice,
    sorted,
    str,
    sum,
    tuple,
    zip,
)
BUILTIN_NAMES = frozenset(f.__name__ for f in BUILTIN_FUNCTIONS)

# Every name generated code finds without defining it (``print`` is compiled into
# RestrictedPython's collector); the static check refuses any other free name.
AVAILABLE_NAMES = frozenset(
    [
        *BUILTIN_NAMES,
        *(e.__name__ for e in EXCEPTIONS),
        "True",
        "False",
        "None",
        "np",
        "numpy",
        "math",
        "print",
    ]
)

# The statements a module body may hold (besides docstrings).
MODULE_STATEMENTS = (
    ast.Import,
    ast.ImportFrom,
    ast.FunctionDef,
    ast.Assign,
    ast.AnnAssign,
    ast.AugAssign,
    ast.Pass,
)


def allowed_names(module: str) -> frozenset[str]:
    """The names generated code may take from ``module`` (``numpy``, ``math``, ...).

    Args:
        module: ``"numpy"``, ``"numpy.linalg"``, ``"numpy.fft"``, ``"math"`` or
            ``"typing"``.

    Returns:
        The allowlist (empty for any other module).

    Examples:
        >>> "norm" in allowed_names("numpy.linalg"), "save" in allowed_names("numpy")
        (True, False)
    """
    return {
        "numpy": NUMPY_ALLOWED,
        "numpy.linalg": _LINALG_ALLOWED,
        "numpy.fft": _FFT_ALLOWED,
        "math": _MATH_ALLOWED,
        "typing": _TYPING_ALLOWED,
    }.get(module, frozenset())


def is_dunder_all(stmt: ast.stmt) -> bool:
    """Whether ``stmt`` is a module-level ``__all__ = [...]`` of string constants.

    Args:
        stmt: a statement of the module body.

    Returns:
        ``True`` for ``__all__ = ["a", "b"]`` (list or tuple, optionally annotated).

    Examples:
        >>> is_dunder_all(ast.parse("__all__ = ['revise_state']").body[0])
        True
    """
    if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1:
        target, value = stmt.targets[0], stmt.value
    elif isinstance(stmt, ast.AnnAssign) and stmt.value is not None:
        target, value = stmt.target, stmt.value
    else:
        return False
    return (
        isinstance(target, ast.Name)
        and target.id == "__all__"
        and isinstance(value, (ast.List, ast.Tuple))
        and all(isinstance(e, ast.Constant) and isinstance(e.value, str) for e in value.elts)
    )


def answer_line(line_map: tuple[int, ...] | None, lineno: int | None) -> int | None:
    """Translate a line of the extracted code into the line of the answer it came from.

    Args:
        line_map: per code line, its 1-based line in the answer (0: a line the
            extraction inserted), from :func:`~lesr_torchrl.codegen.extract.extract_code_lines`;
            ``None`` when the code is the whole file.
        lineno: 1-based line in the code.

    Returns:
        The answer's line (``lineno`` itself when it cannot be translated).

    Examples:
        >>> answer_line((4, 5, 0, 9), 2), answer_line(None, 2), answer_line((4,), 7)
        (5, 2, 7)
    """
    if line_map and lineno is not None and 1 <= lineno <= len(line_map) and line_map[lineno - 1]:
        return line_map[lineno - 1]
    return lineno
