"""Safe parsing of trajectory expressions in `t` into sympy, with exact derivatives.

Expressions come from other people's files, so raw text is never given to `eval` or
`sympy.sympify`: the text is parsed by Python's `ast` into a syntax tree, and only a whitelist
of nodes is turned into sympy objects: numbers, the names ``t`` and ``pi``, the operators
``+ - * / **``, parentheses and the functions ``sin cos tan exp log sqrt abs`` of one argument.

Every input is bounded before sympy builds anything: the text's length, the tree's size and
nesting, each literal's magnitude, and the size the second derivative would have; while the
tree is built, every number sympy folds is checked (magnitude and bits, powers before they are
taken), so no expression can make sympy run or allocate without bound.
"""

from __future__ import annotations

import ast
import warnings

import numpy as np
import sympy

T = sympy.Symbol("t", real=True)
_FUNCTIONS = {
    "sin": sympy.sin, "cos": sympy.cos, "tan": sympy.tan, "exp": sympy.exp,
    "log": sympy.log, "sqrt": sympy.sqrt, "abs": sympy.Abs,
}
_NAMES = {"t": T, "pi": sympy.pi}
MAX_LENGTH = 2000  # [characters] of one expression
MAX_NODES = 500  # syntax-tree nodes (numbers, names, operators, calls)
MAX_DEPTH = 40  # nesting of calls, powers and parentheses (a chain of + - or * / is one level)
MAX_MAGNITUDE = 1e100  # largest |number| in an expression, literal or folded by sympy
MAX_BITS = 8192  # [bits] of an exact rational's numerator plus denominator
MAX_DERIVATIVE_SIZE = 5000  # [tree nodes] of the second derivative, estimated from the syntax
MAX_WORK = 5e7  # [tree nodes x samples] evaluating an expression and its derivatives
_CHUNK = 4096  # [samples] evaluated at once
_NON_FINITE = (sympy.zoo, sympy.nan, sympy.oo, -sympy.oo)
_ADD, _MUL = (ast.Add, ast.Sub), (ast.Mult, ast.Div)
_MAX_INT = int(MAX_MAGNITUDE)


class ExpressionError(ValueError):
    """The text is not an allowed expression; the message says which part is not.

    Attributes:
        everywhere: True when the expression is valid but not finite at any sample (e.g.
            ``1/0``); the caller then names the first sample.
    """

    def __init__(self, message, everywhere=False):
        super().__init__(message)
        self.everywhere = everywhere


def parse(text):
    """Parse one expression in `t`.

    Args:
        text: e.g. ``"0.7 + 0.1*sin(4*t)"``.

    Returns:
        sympy expression in the real symbol `T`.

    Raises:
        ExpressionError: syntax error, a name or function outside the whitelist, any other
            construct (attribute access, subscripts, keywords, lambdas, strings...), or an
            expression over the limits (`MAX_LENGTH`, `MAX_NODES`, `MAX_DEPTH`,
            `MAX_MAGNITUDE`, `MAX_BITS`, `MAX_DERIVATIVE_SIZE`).
    """
    if not isinstance(text, str):
        raise ExpressionError(f"expression must be a string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"expression longer than {MAX_LENGTH} characters")
    try:
        with warnings.catch_warnings():  # e.g. "invalid decimal literal": the error says it
            warnings.simplefilter("ignore", SyntaxWarning)
            tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"syntax error in {_short(text)}: {exc.msg}") from None
    except (ValueError, RecursionError, MemoryError) as exc:
        raise ExpressionError(f"syntax error in {_short(text)}: {exc}") from None
    _check_tree(tree.body)
    size = _sizes(tree.body)[2]
    if size > MAX_DERIVATIVE_SIZE:
        raise ExpressionError(f"too complex: its second derivative would have about {size} "
                              f"terms (at most {MAX_DERIVATIVE_SIZE})")
    try:
        return _build(tree.body)
    except RecursionError:
        raise ExpressionError("too deeply nested for sympy") from None


def _short(text, n=60):
    return repr(text) if len(text) <= n else repr(text[:n]) + "..."


def _chain(node, ops):
    """Operands of a left-nested chain of `ops` (``a - b + c``), each with its operator."""
    out = []
    while isinstance(node, ast.BinOp) and isinstance(node.op, ops):
        out.append((type(node.op), node.right))
        node = node.left
    out.append((None, node))
    return out[::-1]


def _children(node):
    """The operands of `node` as they are nested (chains and unary signs flattened)."""
    if isinstance(node, ast.BinOp) and isinstance(node.op, _ADD + _MUL):
        return [n for _, n in _chain(node, _ADD if isinstance(node.op, _ADD) else _MUL)]
    if isinstance(node, ast.BinOp):
        return [node.left, node.right]
    if isinstance(node, ast.UnaryOp):
        while isinstance(node, ast.UnaryOp):
            node = node.operand
        return [node]
    if isinstance(node, ast.Call):
        return list(node.args)
    return []


def _check_tree(root):
    """Whitelist, size and nesting of the syntax tree, without recursion."""
    if sum(isinstance(n, ast.expr) for n in ast.walk(root)) > MAX_NODES:
        raise ExpressionError(f"too long: more than {MAX_NODES} numbers, names and operators")
    stack = [(root, 1)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise ExpressionError(f"nested more than {MAX_DEPTH} levels deep")
        _check_node(node)
        stack.extend((child, depth + 1) for child in _children(node))


def _check_node(node):
    if isinstance(node, ast.Constant):
        value = node.value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ExpressionError(f"constant {_short(repr(value))} is not a number")
        if isinstance(value, float) and not np.isfinite(value):
            raise ExpressionError(f"constant {value!r} is not finite")
        if abs(value) > MAX_MAGNITUDE:
            raise ExpressionError(f"number {_short(str(value))} is larger than {MAX_MAGNITUDE:g}")
    elif isinstance(node, ast.Name):
        if node.id not in _NAMES:
            raise ExpressionError(f"unknown name {node.id!r} (allowed: t, pi)")
    elif isinstance(node, ast.UnaryOp):
        if not isinstance(node.op, ast.USub | ast.UAdd):
            raise ExpressionError(f"{_short(ast.unparse(node))} is not allowed in an expression")
    elif isinstance(node, ast.BinOp):
        if not isinstance(node.op, _ADD + _MUL + (ast.Pow,)):
            raise ExpressionError(f"{_short(ast.unparse(node))} is not allowed in an expression")
    elif isinstance(node, ast.Call):
        name = node.func.id if isinstance(node.func, ast.Name) else None
        if name not in _FUNCTIONS:
            shown = name if name is not None else ast.unparse(node.func)[:60]
            raise ExpressionError(
                f"unknown function {shown!r} (allowed: {', '.join(sorted(_FUNCTIONS))})")
        if node.keywords or len(node.args) != 1:
            raise ExpressionError(f"function {name!r} takes exactly one argument")
    else:
        raise ExpressionError(f"{_short(ast.unparse(node))} is not allowed in an expression")


_CONSTANT = (1, 1, 1, True)


def _sizes(node):
    """Tree sizes of `node`: (value, first derivative, second derivative, is it constant).

    By the sum, product and chain rules written out without simplification: an upper bound of
    the size of sympy's derivatives, known before sympy builds anything.
    """
    if isinstance(node, ast.Constant) or isinstance(node, ast.Name) and node.id != "t":
        return _CONSTANT
    if isinstance(node, ast.Name):
        return 1, 1, 1, False
    if isinstance(node, ast.UnaryOp):
        s, d, e, c = _sizes(_children(node)[0])
        return s + 1, d + 1, e + 1, c
    if isinstance(node, ast.BinOp) and isinstance(node.op, _ADD):
        parts = [_sizes(n) for n in _children(node)]
        return (*(sum(p[i] for p in parts if not p[3]) + 1 for i in range(3)),
                all(p[3] for p in parts))
    if isinstance(node, ast.BinOp) and isinstance(node.op, _MUL):
        acc = None
        for op, n in _chain(node, _MUL):
            part = _sizes(n) if op is not ast.Div else _power(_sizes(n), _CONSTANT)
            acc = part if acc is None else _product(acc, part)
        return acc
    if isinstance(node, ast.BinOp):
        return _power(_sizes(node.left), _sizes(node.right))
    return _function(_sizes(node.args[0]))


def _product(a, b):
    (sa, da, ea, ca), (sb, db, eb, cb) = a, b
    if ca or cb:  # (c b)' = c b'
        (sc, _, _, _), (sv, dv, ev, _) = (a, b) if ca else (b, a)
        return sa + sb + 1, sc + dv + 1, sc + ev + 1, ca and cb
    # (ab)' = a'b + ab';  (ab)'' = a''b + 2a'b' + ab''
    return sa + sb + 1, da + sb + sa + db + 3, ea + sb + 2 * (da + db) + sa + eb + 6, False


def _function(g):
    s, d, e, c = g
    if c:
        return s + 1, 1, 1, True
    # f(g)' = f'(g) g';  f(g)'' = f''(g) g'^2 + f'(g) g''
    return s + 1, s + d + 4, 2 * s + 2 * d + e + 12, False


def _power(a, b):
    if not b[3]:  # a**b = exp(b log a)
        return _function(_product(b, _function(a)))
    (sa, da, ea, ca), (sb, _, _, _) = a, b
    if ca:
        return sa + sb + 1, 1, 1, True
    # (a**c)' = c a**(c-1) a';  (a**c)'' = c(c-1) a**(c-2) a'^2 + c a**(c-1) a''
    return sa + sb + 1, sa + sb + da + 5, 2 * sa + 2 * sb + 2 * da + ea + 12, False


def _build(node):
    if isinstance(node, ast.Constant):
        # exact binary value of the double: derivatives and printing then lose no digits
        return sympy.Rational(node.value)
    if isinstance(node, ast.Name):
        return _NAMES[node.id]
    if isinstance(node, ast.UnaryOp):
        sign, inner = 1, node
        while isinstance(inner, ast.UnaryOp):
            sign, inner = (-sign if isinstance(inner.op, ast.USub) else sign), inner.operand
        return _checked(sign * _build(inner), node)
    if isinstance(node, ast.BinOp) and isinstance(node.op, _ADD):
        terms = [_build(n) if op is not ast.Sub else -_build(n)
                 for op, n in _chain(node, _ADD)]
        return _checked(sympy.Add(*terms), node)
    if isinstance(node, ast.BinOp) and isinstance(node.op, _MUL):
        factors = [_build(n) if op is not ast.Div else _pow(_build(n), sympy.Integer(-1), node)
                   for op, n in _chain(node, _MUL)]
        return _checked(sympy.Mul(*factors), node)
    if isinstance(node, ast.BinOp):
        return _pow(_build(node.left), _build(node.right), node)
    return _checked(_FUNCTIONS[node.func.id](_build(node.args[0])), node)


def _bits(r):
    return int(r.p).bit_length() + int(r.q).bit_length()


def _pow(base, exponent, node):
    """``base**exponent``, refused before sympy folds a power of a number that is too large."""
    if exponent.is_Integer and abs(exponent) > 1:
        bits = max((_bits(r) for r in base.atoms(sympy.Rational)), default=0)
        if bits * abs(int(exponent)) > MAX_BITS:
            raise ExpressionError(f"{_short(ast.unparse(node))}: the exact power would need "
                                  f"more than {MAX_BITS} bits")
    return _checked(sympy.Pow(base, exponent), node)


def _checked(obj, node):
    """`obj` (the sympy value of `node`) if every number in it is finite and not too large."""
    if obj.has(*_NON_FINITE):
        raise ExpressionError(f"{_short(ast.unparse(node))} is not finite", everywhere=True)
    for r in obj.atoms(sympy.Rational):
        if _bits(r) > MAX_BITS or abs(r.p) > _MAX_INT * r.q:
            raise ExpressionError(f"{_short(ast.unparse(node))}: number larger than "
                                  f"{MAX_MAGNITUDE:g} or longer than {MAX_BITS} bits")
    if obj.is_number and not obj.is_Rational:
        try:
            value = complex(obj.evalf(20))
        except (TypeError, ValueError, OverflowError):
            value = complex("inf")
        if np.isnan(value):
            raise ExpressionError(f"{_short(ast.unparse(node))} is not finite", everywhere=True)
        if abs(value) > MAX_MAGNITUDE:
            raise ExpressionError(f"{_short(ast.unparse(node))} is larger than "
                                  f"{MAX_MAGNITUDE:g}")
    return obj


def _no_delta(expr):
    # d/dt |f| = sign(f) f'; the next derivative holds DiracDelta(f), zero except on a
    # measure-zero set where the second derivative does not exist: take its one-sided value 0.
    return expr.replace(sympy.DiracDelta, lambda *args: sympy.Integer(0))


def evaluate_with_derivatives(expr, t):
    """Values and exact first and second time derivatives of `expr` at the times `t`.

    Args:
        expr: sympy expression in `T` (from `parse`).
        t: sample times [s], shape (N,).

    Returns:
        (value, first, second), each shape (N,), float64; NaN where the value is not finite or
        not real (an imaginary part), left for the caller to report with its time.

    Raises:
        ExpressionError: the derivatives cannot be taken exactly, or evaluating them at every
            sample would exceed `MAX_WORK`.
    """
    levels = [expr]
    for _ in range(2):
        levels.append(_no_delta(sympy.diff(levels[-1], T)))
    if levels[-1].has(sympy.Derivative):
        raise ExpressionError("sympy cannot differentiate it exactly (abs of an expression it "
                              "cannot prove real, such as abs(sqrt(t)))")
    size = sum(sum(1 for _ in sympy.preorder_traversal(e)) for e in levels)
    if size * t.size > MAX_WORK:
        raise ExpressionError(f"too costly: it and its derivatives have {size} terms, to be "
                              f"evaluated at {t.size} samples (at most {MAX_WORK:.0e} terms x "
                              "samples); use a larger step or a simpler expression")
    with np.errstate(all="ignore"):
        return tuple(_values(e, t) for e in levels)


def _values(e, t):
    if e.has(*_NON_FINITE):
        return np.full(t.shape, np.nan)
    out = np.empty(t.shape)
    try:
        f = sympy.lambdify(T, e, modules="numpy")
        for start in range(0, t.size, _CHUNK):  # temporaries stay in the cache
            part = t[start:start + _CHUNK]
            raw = np.broadcast_to(np.asarray(f(part)), part.shape)
            if np.iscomplexobj(raw):
                raw = np.where(raw.imag == 0, raw.real, np.nan)
            out[start:start + _CHUNK] = raw
    except (OverflowError, ZeroDivisionError, ValueError, TypeError):
        # a number beyond float range (e.g. a large power's coefficient): not finite anywhere
        return np.full(t.shape, np.nan)
    except RecursionError:
        raise ExpressionError("too deeply nested to evaluate") from None
    return out
