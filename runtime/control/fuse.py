"""Fused steps: a controller's ``step`` with its helpers written out, built at construction.

CPython pays for every Python call a step makes (the frame, the argument
binding, the tuple a multi-value return packs and the caller unpacks): the
rig ARCNN step calls a dozen small helpers a sample, and those calls cost
about as much as the arithmetic they carry.  :func:`fuse` writes such a step
out once, at construction: from the plain method's source it replaces each
statement that calls a helper written in Python by the helper's own body,
its locals renamed apart, its arguments evaluated where the call evaluated
them and each ``return`` made the assignment of the call's result.  The
helpers stay the one definition of their equations; the fused step runs
their operations in their order (the same program with the calls taken
out, so its results are the plain step's to the bit:
tests/test_control_kernels.py compares the two).

Pure and standard library only: no I/O, no clock (floor 1, as the controllers).
"""
from __future__ import annotations

import ast
import builtins
import copy
import inspect
import itertools
import linecache
import math
import re
import struct
import textwrap
import threading
import types


class _NotFusable(Exception):
    """A call :func:`fuse` does not write out (it stays a call)."""


_MISSING = object()


def _is_literal(value) -> bool:
    """True for what the fused code writes as a literal: ``None``, a ``bool``, ``int``, ``str`` or
    finite ``float`` of exactly that type (a subclass, numpy's float64 say, has arithmetic of its
    own: ``1.0 / np.float64(0.0)`` is inf where ``1.0 / 0.0`` raises), and tuples of these."""
    t = type(value)
    if t is float:
        return value == value and value not in (math.inf, -math.inf)
    if t is tuple:
        return all(_is_literal(v) for v in value)
    return value is None or t is bool or t is int or t is str


def _value_key(value):
    """A value as fuse's cache compares it (exact: a float by its bits, -0.0 and NaNs included,
    every number with its type, tuples element by element), or None if it is not a value."""
    t = type(value)
    if t is float:
        return (t, struct.pack("<d", value))
    if value is None or t is bool or t is int or t is str:
        return (t, value)
    if t is tuple:
        keys = tuple(_value_key(v) for v in value)
        return None if any(k is None for k in keys) else (t, keys)
    return None


def _describe(value, path: tuple[str, ...], paths: dict[int, tuple[str, ...]]) -> tuple:
    """What a read gave, as :func:`fuse`'s cache compares it: a value by :func:`_value_key`, a
    method by its function and the path of the object it is bound to (the code wrote it out for
    that object), an object seen before by its first path (the code may share one name for both),
    another object by its type (registering its path)."""
    if value is _MISSING:
        return ("missing",)
    if isinstance(value, types.MethodType):
        return ("method", value.__func__, paths.get(id(value.__self__)))
    key = _value_key(value)
    if key is not None:
        return ("value", key)
    if id(value) in paths:
        return ("same", paths[id(value)])
    paths[id(value)] = path
    return ("object", type(value))


def _global_value(fn_globals: dict, name: str):
    """What the global ``name`` of a function with ``fn_globals`` is now (as :meth:`_Fuser.global_name` found it)."""
    if name in fn_globals:
        return fn_globals[name]
    return getattr(builtins, name, _MISSING)


def _globals_hold(globals_read, ns: dict) -> bool:
    return all(_global_value(g, name) is ns.get(ns_name, _MISSING) for g, name, ns_name in globals_read)


def _replay(instance, reads) -> dict[tuple[str, ...], object] | None:
    """What each recorded path gives on ``instance``, if every read gives what it gave, else None."""
    paths: dict[int, tuple[str, ...]] = {id(instance): ()}
    at: dict[tuple[str, ...], object] = {(): instance}
    for path, seen in reads:
        value = getattr(at[path[:-1]], path[-1], _MISSING)
        if seen[0] == "same":
            if value is not at[seen[1]]:
                return None
        elif seen[0] == "finite float":  # a template's slot: any finite float of that sign
            if type(value) is not float or not _is_literal(value) or _sign_bit(value) != seen[1]:
                return None
        elif _describe(value, path, paths) != seen:
            return None
        at[path] = value
    return at


def _sign_bit(value: float) -> bool:
    return math.copysign(1.0, value) < 0.0


#: Where a literal written from a fixed float attribute came from (an attribute of its node, kept
#: by copies): its path from the instance.  Unless a decision read it (see _known), the fused
#: source keeps a slot there, and an instance that differs only in such values (a gain sweep)
#: reuses the rewrite and only compiles the source with its own values.
_FIXED_PATH = "fused_fixed_path"
_SLOT = "_fused_slot_{}_"
_SLOT_RE = re.compile(r"\b_fused_slot_(\d+)_\b")


def _slot_text(value: float) -> str:
    """A finite float as an atom of source: ``repr`` is exact; a negative one in parentheses
    (CPython folds ``(-2.0)`` to the constant, as it folds the parser's ``-2.0``)."""
    return f"(-{-value!r})" if _sign_bit(value) else repr(value)


def _fill(template: str, values) -> str:
    if not values:  # (a template without slots is the source: see _rewrite)
        return template
    return _SLOT_RE.sub(lambda m: _slot_text(values[int(m.group(1))]), template)


class _Slots(ast.NodeTransformer):
    """The literals of fixed float attributes no decision read, as slot names (a template);
    ``paths`` and ``values`` list the slots in order."""

    def __init__(self, structural: set):
        self.structural = structural
        self.paths: list[tuple[str, ...]] = []
        self.values: list[float] = []
        self.index: dict[tuple[str, ...], int] = {}
        self.made: dict[int, ast.expr] = {}  # id of each slot name written -> the literal it replaced

    def visit(self, node):
        path = getattr(node, _FIXED_PATH, None)
        if path is not None and path not in self.structural:
            ok, value = _constant_of(node)
            k = self.index.get(path)
            if k is None:
                k = self.index[path] = len(self.paths)
                self.paths.append(path)
                self.values.append(value)
            if not (ok and type(value) is float and _value_key(value) == _value_key(self.values[k])):
                raise _NotFusable(node)  # (one attribute, two values: cannot be; fuse stays plain)
            name = ast.copy_location(ast.Name(_SLOT.format(k), ast.Load()), node)
            self.made[id(name)] = node
            return name
        return super().visit(node)


class _Unslot(ast.NodeTransformer):
    """A template's slot names back as the literals they replaced."""

    def __init__(self, made: dict[int, ast.expr]):
        self.made = made

    def visit_Name(self, node: ast.Name):
        return self.made.get(id(node), node)


# Statements and expressions a written-out body may not contain: they open a scope, bind
# names other than by assignment, or could hold a return that is not a branch's last word.
_REFUSED = (ast.Global, ast.Nonlocal, ast.Lambda, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef,
            ast.ListComp, ast.SetComp, ast.DictComp, ast.GeneratorExp, ast.NamedExpr, ast.Try, ast.With,
            ast.Import, ast.ImportFrom, ast.Yield, ast.YieldFrom, ast.Await, ast.Match)


_SOURCES: dict = {}  # code object -> its function's source, or None (none, or not what runs)


def _function_source(fn) -> str | None:
    """``fn``'s source, if it is the source of the code that runs: a file edited since it was
    imported, a method that needs its class (name mangling, ``super()``) or a generated
    function has none (found once per function)."""
    code = fn.__code__
    if code not in _SOURCES:
        source = None
        try:
            text = textwrap.dedent(inspect.getsource(fn))
            compiled = [c for c in compile(text, code.co_filename, "exec").co_consts
                        if isinstance(c, types.CodeType) and c.co_name == code.co_name]
            doc = 1 if fn.__doc__ is not None else 0  # (dedenting changed the docstring's indentation)
            if len(compiled) == 1 and compiled[0].co_consts[doc:] == code.co_consts[doc:] and all(
                    getattr(compiled[0], f) == getattr(code, f) for f in
                    ("co_code", "co_names", "co_varnames", "co_freevars")):
                source = text
        except (OSError, TypeError, SyntaxError, ValueError):
            pass
        _SOURCES[code] = source
    return _SOURCES[code]


def _parse_function(fn) -> ast.FunctionDef:
    source = _function_source(fn) if isinstance(fn, types.FunctionType) else None
    if source is None:
        raise _NotFusable(fn)  # no source (a generated kernel, a C function)
    node = ast.parse(source).body[0]
    if not isinstance(node, ast.FunctionDef) or node.decorator_list:
        raise _NotFusable(fn)
    body = node.body
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
            and isinstance(body[0].value.value, str):
        node.body = body[1:] or [ast.Pass()]  # the docstring
    return node


def _bound_names(body: list[ast.stmt]) -> dict[str, int]:
    """How often each name is bound in ``body``; refuses what :data:`_REFUSED` lists."""
    counts: dict[str, int] = {}
    for node in ast.walk(ast.Module(body=body, type_ignores=[])):
        if isinstance(node, _REFUSED):
            raise _NotFusable(node)
        if isinstance(node, ast.Name) and isinstance(node.ctx, (ast.Store, ast.Del)):
            counts[node.id] = counts.get(node.id, 0) + 1
    return counts


def _returns(node_or_body) -> bool:
    root = node_or_body if isinstance(node_or_body, ast.AST) else ast.Module(body=node_or_body, type_ignores=[])
    return any(isinstance(n, ast.Return) for n in ast.walk(root))


def _lower_returns(stmts: list[ast.stmt], target) -> list[ast.stmt]:
    """A callee's body with each ``return x`` made ``target = x`` (nothing for a call statement) and
    what follows a taken return skipped: the rest of the body moves into the branches that go on."""
    out: list[ast.stmt] = []
    for i, s in enumerate(stmts):
        if isinstance(s, ast.Return):
            value = s.value if s.value is not None else ast.Constant(None)
            if target is not None:
                # ``a, b = x, y`` unpacks no tuple: CPython assigns the values as they are.
                out.append(ast.Assign([target], value))
            elif not isinstance(value, (ast.Constant, ast.Name)):
                out.append(ast.Expr(value))
            return out or [ast.Pass()]
        if isinstance(s, ast.If) and _returns(s):
            rest = stmts[i + 1:]
            # Two copies of the rest, one a branch: each is written out on its own (block()
            # replaces the bodies of the ifs it visits, so one shared node would be visited twice).
            orelse = s.orelse + copy.deepcopy(rest)
            out.append(ast.If(s.test, _lower_returns(s.body + rest, target),
                              _lower_returns(orelse, target) if orelse or target is not None else []))
            return out
        if _returns(s):
            raise _NotFusable(s)  # a return inside a loop
        out.append(s)
    if target is not None:  # the end of the body returns None
        out.append(ast.Assign([target], ast.Constant(None)))
    return out or [ast.Pass()]


def _literal(value) -> ast.expr:
    """``value`` as the parser would give it: a negative number (or -0.0) is ``-`` of a positive
    one, so that unparsing respects precedence (``(-2.0) ** x``); CPython folds it back."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and _sign_bit(value):
        return ast.UnaryOp(ast.USub(), ast.Constant(-value))
    return ast.Constant(value)


def _constant_of(expr: ast.expr):
    """``(True, value)`` for a literal (as :func:`_literal` writes it), else ``(False, None)``."""
    if isinstance(expr, ast.Constant):
        return True, expr.value
    if isinstance(expr, ast.UnaryOp) and isinstance(expr.op, ast.USub) and isinstance(expr.operand, ast.Constant) \
            and isinstance(expr.operand.value, (int, float)) and not isinstance(expr.operand.value, bool):
        return True, -expr.operand.value
    return False, None


def _known(expr: ast.expr, objects: dict, identity: bool = False, note=None):
    """``(True, value)`` if ``expr`` has one value whatever the state (constants, comparisons of
    constants, the identity of a fixed object), else ``(False, None)``.  ``objects``: the fused
    namespace's ``…_fixed`` globals (a local of that name is the method's own: a plain value
    bound to it, ``gain_fixed = self.gain``, is no fixed one).

    A fixed object is known by its identity only (``identity``: an operand of ``is``): it is never
    rebound, but a list may change in place, so its truth, its length and its ``==`` are the
    running code's to find (a fixed inf or NaN, a float, is known by its value).

    ``note(path)`` is told the path of each fixed float literal the answer read: the code
    now depends on its value, not only on its place."""
    import operator

    ok, value = _constant_of(expr)
    if ok:
        if note is not None:
            # (``-self.k`` is ``-`` of k's literal: the path is the operand's)
            for node in (expr, getattr(expr, "operand", None)):
                path = getattr(node, _FIXED_PATH, None)
                if path is not None:
                    note(path)
        return True, value
    if isinstance(expr, ast.Name) and expr.id in objects:
        value = objects[expr.id]
        if identity or type(value) is float:
            return True, value
        return False, None
    if isinstance(expr, ast.UnaryOp) and isinstance(expr.op, ast.Not):
        ok, v = _known(expr.operand, objects, note=note)
        return (True, not v) if ok else (False, None)
    if isinstance(expr, ast.Compare):
        ops = {ast.Lt: operator.lt, ast.LtE: operator.le, ast.Gt: operator.gt, ast.GtE: operator.ge,
               ast.Eq: operator.eq, ast.NotEq: operator.ne, ast.Is: operator.is_, ast.IsNot: operator.is_not}
        by_identity = all(type(op) in (ast.Is, ast.IsNot) for op in expr.ops)
        values = [_known(e, objects, by_identity, note) for e in [expr.left, *expr.comparators]]
        if all(ok for ok, _ in values) and all(type(op) in ops for op in expr.ops):
            vals = [v for _, v in values]
            for op, a, b in zip(expr.ops, vals, vals[1:]):
                # Two values (floats, ints, strings: what the cache compares by value) are the
                # same object or not as the instance made them: ``self.lo is self.hi`` is the
                # running code's to find.  None and the bools are one object each.
                if type(op) in (ast.Is, ast.IsNot) and not any(v is None or type(v) is bool for v in (a, b)) \
                        and _value_key(a) is not None and _value_key(b) is not None:
                    return False, None
            try:
                return True, all(ops[type(op)](a, b) for op, a, b in zip(expr.ops, vals, vals[1:]))
            except Exception:  # (a comparison that would raise is left to raise when it runs)
                return False, None
    return False, None


class _Fold(ast.NodeTransformer):
    """Fixed attributes (a class's ``fixed_attributes``) read as their values, and the branches
    their values decide taken at once: what the generated kernels do with their constants."""

    def __init__(self, fuser: "_Fuser"):
        self.fuser = fuser

    def visit_Call(self, node: ast.Call):
        if isinstance(node.func, ast.Attribute):  # a method stays looked up (it may be written out)
            node.func.value = self.visit(node.func.value)
            try:
                obj = self.fuser.resolve(node.func.value)
            except _NotFusable:
                obj = _MISSING
            if node.func.attr in getattr(type(obj), "fixed_attributes", ()):
                fn = self.fuser.get(obj, node.func.attr)
                if isinstance(fn, types.FunctionType):  # a generated kernel: a global, not a lookup
                    node.func = ast.copy_location(self.fuser.constant(node.func.attr, fn), node.func)
        else:
            node.func = self.visit(node.func)
        node.args = [self.visit(a) for a in node.args]
        node.keywords = [self.visit(k) for k in node.keywords]
        return node

    def visit_Compare(self, node: ast.Compare):
        """An operand of ``is`` that is a fixed value other than None or a bool (a float, an int,
        a string) stays a load: such a value is the object the instance holds, its literal would
        be another (or one the compiler shares), and the cache compares values, not identities."""
        operands = [node.left, *node.comparators]

        def singleton(e):  # (``x is None``: x's literal is as good as x)
            return isinstance(e, ast.Constant) and (e.value is None or type(e.value) is bool)

        by_identity = {i + d for i, op in enumerate(node.ops) if type(op) in (ast.Is, ast.IsNot)
                       for d in (0, 1) if not singleton(operands[i + 1 - d])}
        for i, e in enumerate(operands):
            if i in by_identity and isinstance(e, ast.Attribute):
                self.generic_visit(e)
                folded = self.visit_Attribute(e, visited=True)
                value = _MISSING
                if folded is not e:
                    ok, value = _constant_of(folded)
                    if not ok and isinstance(folded, ast.Name):
                        value = self.fuser.fixed_values.get(folded.id, _MISSING)
                operands[i] = e if value is not None and type(value) is not bool \
                    and _value_key(value) is not None else folded
            else:
                operands[i] = self.visit(e)
        node.left, node.comparators = operands[0], operands[1:]
        return node

    def visit_Attribute(self, node: ast.Attribute, visited: bool = False):
        if not visited:
            self.generic_visit(node)
        if not isinstance(node.ctx, ast.Load):
            return node
        try:
            obj = self.fuser.resolve(node.value)
        except _NotFusable:
            return node
        if node.attr not in getattr(type(obj), "fixed_attributes", ()):
            return node
        value = self.fuser.get(obj, node.attr)
        if value is _MISSING:
            return node
        base = self.fuser.paths.get(id(obj))
        path = None if base is None else base + (node.attr,)
        return ast.copy_location(self.fuser.constant(node.attr, value, path), node)

    def visit_If(self, node: ast.If):
        self.generic_visit(node)
        node.test = self.test(node.test)
        ok, value = _known(node.test, self.fuser.fixed_values, note=self.fuser.structural.add)
        if ok:
            return (node.body if value else node.orelse) or [ast.Pass()]
        return node

    def visit_IfExp(self, node: ast.IfExp):
        self.generic_visit(node)
        ok, value = _known(node.test, self.fuser.fixed_values, note=self.fuser.structural.add)
        if ok:
            return node.body if value else node.orelse
        return node

    def test(self, expr: ast.expr) -> ast.expr:
        """An ``if`` test without its constant operands of ``and`` (true) and ``or`` (false): its
        truth is the rest's, and each of the rest is evaluated or not as before."""
        if not isinstance(expr, ast.BoolOp):
            return expr
        neutral = isinstance(expr.op, ast.And)
        values = []
        for v in expr.values:
            ok, value = _known(v, self.fuser.fixed_values, note=self.fuser.structural.add)
            if not (ok and bool(value) == neutral):
                values.append(v)
        if not values:
            return ast.Constant(neutral)
        return values[0] if len(values) == 1 else ast.BoolOp(expr.op, values)


def _split_assignments(stmts: list[ast.stmt]) -> list[ast.stmt]:
    """``a, b, c, d = x, y, z, w`` as four assignments where that is the same program: CPython packs
    and unpacks a tuple for four targets or more.  Split are assignments to locals whose values
    read none of the targets, and assignments to attributes of plain names (``est.x2d, … =``)
    from locals and constants (nothing there can raise between two stores, or read a target)."""
    out: list[ast.stmt] = []
    for s in stmts:
        for field in ("body", "orelse"):
            if isinstance(s, (ast.If, ast.For, ast.While)):
                setattr(s, field, _split_assignments(getattr(s, field)))
        if isinstance(s, ast.Assign) and len(s.targets) == 1 and isinstance(s.targets[0], ast.Tuple) \
                and isinstance(s.value, ast.Tuple) and len(s.targets[0].elts) == len(s.value.elts) >= 4:
            targets, values = s.targets[0].elts, s.value.elts
            names = {t.id for t in targets if isinstance(t, ast.Name)}
            read = {n.id for v in values for n in ast.walk(v) if isinstance(n, ast.Name)}
            to_locals = all(isinstance(t, ast.Name) for t in targets) and len(names) == len(targets) \
                and not names & read and not any(isinstance(n, (ast.Call, ast.Starred))
                                                 for v in values for n in ast.walk(v))
            to_attributes = all(isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) for t in targets) \
                and len({(t.value.id, t.attr) for t in targets}) == len(targets) \
                and all(isinstance(v, ast.Name) or _constant_of(v)[0] for v in values)
            if to_locals or to_attributes:
                out.extend(ast.Assign([t], v) for t, v in zip(targets, values))
                continue
        out.append(s)
    return out


class _Substitute(ast.NodeTransformer):
    def __init__(self, values: dict[str, ast.expr]):
        self.values = values  # name -> its literal (a node, copied at each read: it keeps its path)

    def visit_Name(self, node: ast.Name):
        if isinstance(node.ctx, ast.Load) and node.id in self.values:
            return ast.copy_location(copy.deepcopy(self.values[node.id]), node)
        return node


def _propagate(body: list[ast.stmt], bound: dict[str, int]) -> tuple[list[ast.stmt], bool]:
    """Locals bound once, by a statement of ``body`` itself, to a constant: their reads after it
    take the constant, and the assignment goes (``lp = 0.2`` … ``if lp < 1.0``)."""
    values: dict[str, ast.expr] = {}
    out: list[ast.stmt] = []
    changed = False
    for s in body:
        if values:
            s = _Substitute(values).visit(s)
        if isinstance(s, ast.Assign) and len(s.targets) == 1:
            target, value = s.targets[0], s.value
            pairs = None
            if isinstance(target, ast.Name):
                pairs = [(target, value)]
            elif isinstance(target, ast.Tuple) and isinstance(value, ast.Tuple) and len(target.elts) == len(value.elts):
                pairs = list(zip(target.elts, value.elts))
            elif isinstance(target, ast.Tuple) and isinstance(value, ast.Constant) \
                    and isinstance(value.value, tuple) and len(value.value) == len(target.elts):
                pairs = [(t, _literal(v)) for t, v in zip(target.elts, value.value)]
            if pairs is not None:
                keep = []
                for t, v in pairs:
                    if isinstance(t, ast.Name) and bound.get(t.id) == 1 and _constant_of(v)[0]:
                        values[t.id] = v
                        changed = True
                    else:
                        keep.append((t, v))
                if len(keep) == len(pairs):
                    out.append(s)
                elif len(keep) == 1:
                    out.append(ast.Assign([keep[0][0]], keep[0][1]))
                elif keep:
                    out.append(ast.Assign([ast.Tuple([t for t, _ in keep], ast.Store())],
                                          ast.Tuple([v for _, v in keep], ast.Load())))
                continue
        out.append(s)
    return out, changed


class _Rename(ast.NodeTransformer):
    """A body's locals to the names ``rename`` gives them, its globals to the fused namespace's."""

    def __init__(self, fuser: "_Fuser", rename: dict[str, ast.expr], fn_globals: dict):
        self.fuser, self.rename, self.fn_globals = fuser, rename, fn_globals

    def visit_Name(self, node: ast.Name):
        new = self.rename.get(node.id)
        if new is None:
            new = ast.Name(self.fuser.global_name(node.id, self.fn_globals), ast.Load())
        if not isinstance(new, ast.Name):  # a literal argument (a node of _literal's form, with its path)
            return ast.copy_location(copy.deepcopy(new), node)
        return ast.copy_location(ast.Name(new.id, node.ctx), node)


class _Fuser:
    """The state of one fused function: its globals, its locals, and the objects names are bound to."""

    def __init__(self, allowed_modules: tuple[str, ...], max_depth: int):
        self.ns: dict = {"__builtins__": builtins}
        self.locals: set[str] = set()
        self.top_locals: set[str] = set()  # the method's own
        self.live: set[str] = set()  # the locals of the calls being written out
        self.objects: dict[str, object] = {}  # local name -> what it is bound to (resolved now)
        self.fixed_values: dict[str, object] = {}  # the ``…_fixed`` globals fuse made -> their values
        self.allowed, self.max_depth = allowed_modules, max_depth
        self.fresh = itertools.count()
        self.fixed_names: dict[int, str] = {}  # id of a fixed attribute's value -> its global
        # What the fused code depends on, for :func:`fuse`'s cache: the attribute reads from the
        # instance (by path), what each gave, and the globals that are objects of the instance.
        self.paths: dict[int, tuple[str, ...]] = {}
        self.reads: list[tuple[tuple[str, ...], tuple]] = []
        self.ns_paths: dict[str, tuple[str, ...]] = {}
        # The globals it took (functions written out, constants): (module namespace, name, its
        # name in the fused namespace).  The plain code looks them up each call; the fused code
        # holds what they were, so a module global rebound since (a test's monkeypatch, a reload)
        # makes the code stale for the cache and for fused_assumptions_hold.
        self.globals_read: dict[tuple[int, str], tuple[dict, str, str]] = {}
        self.structural: set[tuple[str, ...]] = set()  # fixed float attributes a decision read
        self.marked: set[tuple[str, ...]] = set()  # fixed float attributes written as literals

    def get(self, obj, attr: str):
        """``getattr(obj, attr)`` (:data:`_MISSING` if absent), recorded if ``obj`` is reached from
        the instance."""
        value = getattr(obj, attr, _MISSING)
        base = self.paths.get(id(obj))
        if base is not None:
            path = base + (attr,)
            self.reads.append((path, _describe(value, path, self.paths)))
        return value

    def global_name(self, name: str, fn_globals: dict) -> str:
        """The fused namespace's name for the global ``name`` of a function with ``fn_globals``."""
        if name in fn_globals:
            obj = fn_globals[name]
        elif hasattr(builtins, name):
            obj = getattr(builtins, name)
        else:
            raise _NotFusable(name)
        if name not in self.locals:
            if name not in self.ns:
                self.ns[name] = obj
            if self.ns[name] is obj:
                self.globals_read.setdefault((id(fn_globals), name), (fn_globals, name, name))
                return name
        alias = f"_{name.lstrip('_')}_g{next(self.fresh)}"  # two modules' globals of one name
        self.ns[alias] = obj
        self.globals_read.setdefault((id(fn_globals), name), (fn_globals, name, alias))
        return alias

    def local_name(self, name: str) -> str:
        """A fused name for a local of a body being written out: ``_name``, or ``_name_2``… if that
        one is in use (by the method, a global, or a call still being written out).

        The locals of a written-out call are dead once it is done, so later calls reuse their
        names (one frame slot each): CPython's frame keeps fewer than 256 locals (beyond, every
        access to the rest takes an EXTENDED_ARG)."""
        local, i = f"_{name}", 1
        while local in self.live or local in self.top_locals or local in self.ns:
            i += 1
            local = f"_{name}_{i}"
        self.live.add(local)
        self.locals.add(local)
        return local

    def constant(self, attr: str, value, path: tuple[str, ...] | None = None) -> ast.expr:
        """``value`` in the fused code: a literal for numbers and tuples of them (``repr`` of a
        finite float is exact), else a global of the fused namespace (named ``…_fixed``).
        A float's literal read from the instance at ``path`` is marked with it (see _FIXED_PATH)."""
        if _is_literal(value):
            node = _literal(value)
            if path is not None and type(value) is float:
                setattr(node, _FIXED_PATH, path)
                self.marked.add(path)
            return node
        name = self.fixed_names.get(id(value))
        if name is None:
            name = f"_{attr.lstrip('_')}_{next(self.fresh)}_fixed"
            self.fixed_names[id(value)] = name
            self.ns[name] = value
            self.objects[name] = self.fixed_values[name] = value
            if id(value) in self.paths:
                self.ns_paths[name] = self.paths[id(value)]
        return ast.Name(name, ast.Load())

    def simplify(self, body: list[ast.stmt], bound: dict[str, int]) -> list[ast.stmt]:
        """Fixed attributes as values, the branches they decide taken, constants propagated."""
        for _ in range(4):
            folded: list[ast.stmt] = []
            for st in body:
                new = _Fold(self).visit(st)
                folded.extend(new if isinstance(new, list) else [new])
            body = folded
            body, changed = _propagate(body, bound)
            if not changed:
                break
        return body

    def note_objects(self, body: list[ast.stmt], bound: dict[str, int]) -> None:
        """Names bound once to an attribute of a known object (``force = self.force``)."""
        for st in ast.walk(ast.Module(body=body, type_ignores=[])):
            if isinstance(st, ast.Assign) and len(st.targets) == 1 and isinstance(st.targets[0], ast.Name) \
                    and bound.get(st.targets[0].id) == 1:
                name = st.targets[0].id
                before = len(self.reads)
                try:
                    self.objects[name] = self.resolve(st.value)
                except _NotFusable:
                    continue
                # A plain value (``mass = self.mass_hat``) is no object to write calls of out, and
                # nothing decides on it (only fuse's own ``…_fixed`` globals are known by value): the code holds
                # a load, whatever it is now, so its read is no part of the cache's key.
                if len(self.reads) > before and self.reads[-1][1][0] == "value" and not name.endswith("_fixed") \
                        and isinstance(st.value, ast.Attribute):
                    del self.reads[-1]

    def resolve(self, expr: ast.expr):
        """The object an attribute chain from a known name is bound to now."""
        if isinstance(expr, ast.Name) and expr.id in self.objects:
            return self.objects[expr.id]
        if isinstance(expr, ast.Attribute):
            value = self.get(self.resolve(expr.value), expr.attr)
            if value is not _MISSING:
                return value
        raise _NotFusable(expr)

    def callee(self, call: ast.Call):
        """``(function, its syntax tree, the self expression or None)`` of a call to write out."""
        if call.keywords or any(isinstance(a, ast.Starred) for a in call.args):
            raise _NotFusable(call)
        f = call.func
        if isinstance(f, ast.Attribute):
            owner = self.resolve(f.value)
            bound = self.get(owner, f.attr)
            # Written out with ``f.value`` as its self: a method bound to another object (a
            # callback held here, a classmethod) is not.
            if not isinstance(bound, types.MethodType) or bound.__self__ is not owner:
                raise _NotFusable(call)
            fn, self_expr = bound.__func__, f.value
        elif isinstance(f, ast.Name) and f.id not in self.locals and f.id in self.ns:
            fn, self_expr = self.ns[f.id], None
        else:
            raise _NotFusable(call)
        if not isinstance(fn, types.FunctionType) or fn.__closure__ or fn.__kwdefaults__ \
                or not (fn.__module__ or "").startswith(self.allowed) \
                or fn.__code__.co_kwonlyargcount \
                or fn.__code__.co_flags & (inspect.CO_VARARGS | inspect.CO_VARKEYWORDS):
            raise _NotFusable(call)
        return fn, _parse_function(fn), self_expr

    def block(self, stmts: list[ast.stmt], depth: int) -> list[ast.stmt]:
        out: list[ast.stmt] = []
        for s in stmts:
            out.extend(self.statement(s, depth))
        return out

    def statement(self, s: ast.stmt, depth: int) -> list[ast.stmt]:
        call = target = None
        if isinstance(s, ast.Expr) and isinstance(s.value, ast.Call):
            call = s.value
        elif isinstance(s, ast.Assign) and len(s.targets) == 1 and isinstance(s.value, ast.Call):
            call, target = s.value, s.targets[0]
        if call is not None and depth < self.max_depth:
            try:
                return self.inline(call, target, depth)
            except _NotFusable:
                pass
        if isinstance(s, (ast.If, ast.For, ast.While)):
            s.body = self.block(s.body, depth)
            s.orelse = self.block(s.orelse, depth)
        return [s]

    def inline(self, call: ast.Call, target, depth: int) -> list[ast.stmt]:
        fn, node, self_expr = self.callee(call)
        params = [a.arg for a in node.args.posonlyargs + node.args.args]
        values = ([self_expr] if self_expr is not None else []) + list(call.args)
        defaults = fn.__defaults__ or ()
        missing = len(params) - len(values)
        if missing < 0 or missing > len(defaults):
            raise _NotFusable(call)
        for d in defaults[len(defaults) - missing:]:
            name = f"_default_g{next(self.fresh)}"
            self.ns[name] = d
            values.append(ast.Name(name, ast.Load()))
        bound = _bound_names(node.body)
        prologue: list[ast.stmt] = []
        rename: dict[str, ast.expr] = {}
        for p, v in zip(params, values):
            # A name or constant nobody rebinds is used as it is; anything else is evaluated
            # once, here, in the order the call evaluated its arguments.
            if p not in bound and (isinstance(v, ast.Name) or _constant_of(v)[0]):
                rename[p] = v
            else:
                rename[p] = ast.Name(self.local_name(p), ast.Load())
                prologue.append(ast.Assign([ast.Name(rename[p].id, ast.Store())], v))
        for name in bound:
            if name not in rename:
                rename[name] = ast.Name(self.local_name(name), ast.Load())
        own = {rename[p].id for p, v in zip(params, values) if rename[p] is not v} | {rename[n].id for n in bound}
        for name in own:  # forget what an earlier call bound these names to
            self.objects.pop(name, None)
        try:
            if self_expr is not None:
                self.objects[rename[params[0]].id] = self.resolve(self_expr)
            body = [_Rename(self, rename, fn.__globals__).visit(s) for s in node.body]
            own_bound = {rename[n].id: c for n, c in bound.items()}
            self.note_objects(body, own_bound)
            body = _lower_returns(self.simplify(body, own_bound), target)
            body = self.block(body, depth + 1)  # and the callee's own calls
        finally:
            self.live -= own
        return prologue + body


def fuse(method, instance, allowed_modules: tuple[str, ...] = ("runtime.control.",), max_depth: int = 6):
    """``(bound method, source)``: ``method`` (a plain function of ``self``) with the calls of its
    helpers written out, bound to ``instance``; ``(None, None)`` if it cannot be (no source).

    Written out are the call statements (``f(…)``, ``x = f(…)``, ``a, b = f(…)``) of Python
    functions of ``allowed_modules``: functions the code names as globals, and methods of the
    objects ``self`` holds, reached through attribute chains or names bound once to one
    (``est = self.estimator`` … ``est.update(…)``), resolved on ``instance`` now.  The fused
    method is therefore bound to this instance and to the objects it holds now, as the
    generated kernels are bound to their lists.  Calls inside expressions, calls of
    functions without source (generated kernels) and of C functions stay calls.

    Attributes a class lists in ``fixed_attributes`` (set at construction, never rebound)
    are read now: numbers become literals, objects globals of the fused namespace, and a
    branch their values decide is taken at once.  Nothing else is rewritten: every operation
    keeps its operands and its place.

    Rewritten once per distinct instance: the attribute reads fuse makes are recorded with
    what they gave, and an instance whose reads give the same reuses the rewrite, bound to its
    own objects.  A fixed float whose literal no decision read (a gain, a filter factor) is a
    slot of the rewrite: an instance that differs only there (a sweep over gains) reuses it
    and only compiles it with its own values (a compile, not a rewrite: benchmarks/bench_sweep.py).

    The first time a rewrite is reused with other values it is checked once: written anew for
    those values, it must be the same template with the same slots (a literal that lost its
    path, or a decision the bookkeeping missed, would show there); if it is not, the old
    rewrite serves only its own values from then on.
    """
    key = (method.__code__, type(instance), allowed_modules, max_depth)
    for entry in list(_FUSED.get(key, ())):
        if not _globals_hold(entry["globals"], entry["ns"]):
            continue  # built from module globals since rebound
        # Whether it was checked, seen before its reads: a check on another thread makes them
        # exact before it marks the entry checked.
        checked = entry["checked"]
        at = _replay(instance, entry["reads"])
        if at is None:
            continue
        # Rewritten before from what this instance holds: bind it to this one's objects.
        values = tuple(at[path] for path in entry["slots"])
        # Other values anywhere the key abstracts (a slot, or a literal a branch dropped): check.
        if not checked and _fill_key(tuple(at[path] for path in entry["free"])) != entry["own"]:
            fresh = _rewrite(method, instance, allowed_modules, max_depth)
            if fresh is None:
                return None, None
            same = (fresh["template"], fresh["slots"], fresh["reads"]) == \
                (entry["template"], entry["slots"], entry["reads"])
            if not same:  # the old rewrite serves its own values only; the new one is kept
                entry["reads"] = entry["exact_reads"]
                entry["checked"] = True
                return _bind(fresh, instance, key, method, fresh["at"])
            entry["checked"] = True
            entry["codes"].setdefault(_fill_key(values), fresh["codes"][_fill_key(values)])
        return _bind(entry, instance, None, method, at)
    entry = _rewrite(method, instance, allowed_modules, max_depth)
    if entry is None:
        return None, None
    return _bind(entry, instance, key, method, entry["at"])


def _bind(entry: dict, instance, key, method, at: dict):
    """``(bound method, source)`` of ``entry`` filled with ``instance``'s values and objects (found
    by ``at``, its reads replayed on it); the entry is cached under ``key`` unless that is None."""
    values = tuple(at[path] for path in entry["slots"])
    try:
        code, source = _compiled(entry, values, method.__qualname__)
    except (SyntaxError, RecursionError, MemoryError, ValueError, OverflowError):
        # What _rewrite falls back from, met by a fill with other values: the plain method runs.
        return None, None
    ns = dict(entry["ns"])
    ns.update((name, at[path]) for name, path in entry["ns_paths"].items())
    fn = types.FunctionType(code, ns, method.__name__, method.__defaults__)
    fn.__kwdefaults__ = method.__kwdefaults__
    fn.fused_reads = [(path, ("value", _value_key(at[path])) if seen[0] == "finite float" else seen)
                      for path, seen in entry["reads"]]
    fn.fused_objects, fn.fused_globals = entry["ns_paths"], entry["globals"]
    if key is not None:
        entry.pop("at", None)  # (the instance's objects: not for the cache to hold)
        with _LOCK:
            entries = _FUSED.setdefault(key, [])
            if len(entries) < 32:
                entries.append(entry)
    return types.MethodType(fn, instance), source


def _rewrite(method, instance, allowed_modules, max_depth) -> dict | None:
    """The rewrite of ``method`` for ``instance`` as a cache entry (its template compiled with the
    instance's values, ``at``: its reads replayed on it), or None if it cannot be fused."""
    fuser = _Fuser(allowed_modules, max_depth)
    fuser.paths[id(instance)] = ()
    try:
        node = _parse_function(method)
        bound = _bound_names(node.body)
        arguments = node.args
        every = arguments.posonlyargs + arguments.args + arguments.kwonlyargs + [
            a for a in (arguments.vararg, arguments.kwarg) if a is not None]
        params = [a.arg for a in arguments.posonlyargs + arguments.args]  # params[0]: self
        fuser.locals.update((a.arg for a in every), bound)
        fuser.top_locals.update(fuser.locals)
        fuser.objects[params[0]] = instance
        own = {n: ast.Name(n, ast.Load()) for n in fuser.locals}
        # The fused function is defined under this name in its namespace: a global of the same
        # name (a module's ``step``) gets an alias, or the code would call itself in its place.
        fuser.locals.add(node.name)
        body = [_Rename(fuser, own, method.__globals__).visit(s) for s in node.body]
    except _NotFusable:
        return None
    try:
        fuser.note_objects(body, bound)
        body = _split_assignments(fuser.block(fuser.simplify(body, bound), 0))
        node.decorator_list, node.returns, node.body = [], None, body
        # The defaults are the method's own objects (set on the function below), the annotations
        # are not the fused namespace's to evaluate.
        node.args.defaults = []
        node.args.kw_defaults = [None] * len(node.args.kwonlyargs)
        for a in every:
            a.annotation = None
        slots = _Slots(fuser.structural)
        module = slots.visit(ast.Module(body=[node], type_ignores=[]))
        template = ast.unparse(ast.fix_missing_locations(module)) + "\n"
        # Abstracted in the cache's key: the fixed floats written as literals that no decision
        # read, in the template's slots or gone with a branch other values decided.
        free = fuser.marked - fuser.structural
        if len(_SLOT_RE.findall(template)) != len(slots.made):
            # The slots' text is in the code already (a name, a string): no slots, the source as
            # a rewrite before slots wrote it, every value exact in the key.
            template = ast.unparse(ast.fix_missing_locations(_Unslot(slots.made).visit(module))) + "\n"
            slots.paths, slots.values, free = [], [], set()
        values = tuple(slots.values)
        entry = {"template": template, "slots": slots.paths, "codes": {}, "name": node.name, "checked": False,
                 "exact_reads": fuser.reads, "free": sorted(free),
                 "reads": [(path, ("finite float", _sign_bit(_float_of(seen))) if path in free else seen)
                           for path, seen in fuser.reads]}
        _compiled(entry, values, method.__qualname__)
    except _NotFusable:
        return None
    except (SyntaxError, RecursionError, MemoryError, ValueError, OverflowError):
        # What CPython will not compile (more than 100 levels of indentation: each early return
        # of a written-out body nests what follows it) or the rewrite could not walk: the plain
        # method runs, as it does for a function without source.
        return None
    at = _replay(instance, fuser.reads)
    if at is None:  # (its own reads always replay on it; if not, no cache for it)
        return None
    entry["own"] = _fill_key(tuple(at[path] for path in entry["free"]))  # (each one a read: in at)
    entry.update(ns_paths=fuser.ns_paths, globals=list(fuser.globals_read.values()), at=at,
                 ns={k: v for k, v in fuser.ns.items() if k not in fuser.ns_paths and k != node.name})
    return entry


def _float_of(seen: tuple) -> float:
    """The float a read ``("value", (float, bits))`` gave."""
    return struct.unpack("<d", seen[1][1])[0]


def _fill_key(values: tuple) -> tuple:
    return tuple(struct.pack("<d", v) for v in values)


#: Compiled fills of one rewrite kept, by their values (a sweep revisits a few).
MAX_FILLS_KEPT = 16


def _compiled(entry: dict, values: tuple, qualname: str):
    """``(function code, source)`` of a rewrite's template filled with ``values`` (compiled once per values)."""
    vkey = _fill_key(values)
    hit = entry["codes"].get(vkey)
    if hit is not None:
        return hit
    source = _fill(entry["template"], values)
    # One name per source, so that tracebacks show the fused lines (and controllers built alike share it).
    filename = f"<fused {qualname} {hash(source) & 0xFFFFFFFF:08x}>"
    module_code = compile(source, filename, "exec")
    code = next(c for c in module_code.co_consts if isinstance(c, types.CodeType) and c.co_name == entry["name"])
    _show_in_tracebacks(filename, source)
    with _LOCK:
        codes = entry["codes"]
        codes[vkey] = (code, source)
        while len(codes) > MAX_FILLS_KEPT:
            del codes[next(iter(codes))]
    return code, source


#: Fused sources kept in ``linecache`` for tracebacks, newest last: a sweep over a controller's
#: gains fuses a new source every run, and keeping them all grew a worker by ~30 kB a run.
_SHOWN: dict[str, None] = {}
MAX_SOURCES_SHOWN = 64


_LOCK = threading.Lock()  # the caches and the traceback sources: controllers may be built on two threads at once


def _show_in_tracebacks(filename: str, source: str) -> None:
    with _LOCK:
        linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
        _SHOWN.pop(filename, None)
        _SHOWN[filename] = None
        while len(_SHOWN) > MAX_SOURCES_SHOWN:
            oldest = next(iter(_SHOWN))
            del _SHOWN[oldest]
            linecache.cache.pop(oldest, None)  # its tracebacks lose their lines, nothing else


def fused_assumptions_hold(method) -> bool:
    """True unless ``method`` is a fused method whose instance no longer holds what it was built
    from: a ``fixed_attributes`` entry rebound, or another object where it read one.

    The fused code took those values as literals, so it would go on computing with the old
    ones.  Not for the loop (it walks every recorded read): the simulations check it once a
    run (runtime.sim.direct.finish), so every test that runs a controller checks the promise.
    """
    reads = getattr(getattr(method, "__func__", None), "fused_reads", None)
    if reads is None:
        return True
    # The reads are what fuse's cache compares, which is more than the code took as given: a
    # plain attribute's value (``mass_hat``) was read but stays a load in the fused code.  What
    # it took: fixed attributes' values and objects, and the type of every object it wrote a
    # method of out.
    instance = method.__self__
    paths: dict[int, tuple[str, ...]] = {id(instance): ()}
    at: dict[tuple[str, ...], object] = {(): instance}
    for path, seen in reads:
        owner = at.get(path[:-1], _MISSING)
        value = getattr(owner, path[-1], _MISSING)
        fixed = path[-1] in getattr(type(owner), "fixed_attributes", ())
        now = _describe(value, path, paths)
        if fixed or seen[0] in ("method", "object", "missing"):
            if seen[0] == "same":
                if value is not at.get(seen[1], _MISSING):
                    return False
            elif seen[0] == "object":
                if now[0] not in ("object", "same") or type(value) is not seen[1]:
                    return False
            elif now != seen:
                return False
        at[path] = value
    # The objects the code holds (its ``…_fixed`` globals) must be the ones there now: another
    # object of the same type in a fixed attribute's place (a new list for ``w_hat``) passes the
    # reads, but the code would go on working on the old one.
    ns = method.__func__.__globals__
    return all(ns.get(name, _MISSING) is at.get(path, _MISSING)
               for name, path in getattr(method.__func__, "fused_objects", {}).items()) \
        and _globals_hold(getattr(method.__func__, "fused_globals", ()), ns)



def fused_step_held(controller) -> bool | None:
    """None if ``controller`` runs no fused step, else whether that step still matches it
    (its ``fused_step_holds``: no fixed attribute rebound since it was built)."""
    holds = getattr(controller, "fused_step_holds", None)
    return None if holds is None else bool(holds())


# Fused methods by (method, class, options): each with the reads it depends on (see _Fuser.get).
_FUSED: dict[tuple, list[dict]] = {}
