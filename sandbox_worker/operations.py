"""The operations a grader asks of a student's namespace: files, program, new, call, get, set, and more.

`Operations` needs no pipes and no sandbox: it works on the namespace it is given, in
this process, so the worker's server and an in-kernel session run the same code.

    operations = Operations(namespace, seed=0)
    handle = operations.perform({"op": "new", "class": "QLearning", "kwargs": {"epsilon": 0.1}})
    operations.perform({"op": "call", "handle": handle, "method": "get_action", "args": [1]})

Every request is a dict {"op": one of `wire.OPERATIONS`, ...fields}; a request that
cannot be answered raises `Failure`, whose details are the error part of the reply.
"""

import linecache
import os
import sys
import time

from . import wire
from .failures import Failure, cell_error, describe, internal, safe_str
from .libraries import seed_everything


class Operations:
    """The operations on one namespace and the objects built in it for the grader.

    namespace: the student's globals (a dict the program's cells run in).
    seed: what the generators are seeded with before the program runs.
    after_student_code: called after every call into student code, even one that raised
    (the worker ends a process the student forked there).
    Objects the grader keeps are named by int handles from 1 up.
    """

    def __init__(self, namespace: dict, seed: int, after_student_code=None):
        self.namespace = namespace
        self.seed = seed
        self.after_student_code = after_student_code or (lambda: None)
        self.cells = None  # the program's cell sources, once it has run
        self.objects = {}
        self.next_handle = 1
        self.table = {name: getattr(self, f"op_{name}") for name in wire.OPERATIONS}

    def perform(self, request):
        """The value of one request; raises Failure when it cannot be answered."""
        if not isinstance(request, dict) or request.get("op") not in self.table:
            raise Failure("bad_request", f"unknown request {safe_str(request)[:80]}")
        return self.table[request["op"]](request)

    def answer(self, request) -> dict:
        """The reply to one request, without its id: {"ok": value} or {"error": details}. An
        exception of the worker's own code (perhaps because the student's broke something it
        relies on) is an "internal" error."""
        try:
            return {"ok": self.perform(request)}
        except Failure as failure:
            return {"error": failure.details}
        except Exception as error:
            return {"error": internal(error)}

    def run_student(self, function, *args, **kwargs):
        """Call student code; any exception it raises becomes a "student" Failure with its location."""
        try:
            return function(*args, **kwargs)
        except BaseException as error:
            raise Failure("student", error=error, **describe(error, self.cells)) from None
        finally:
            self.after_student_code()

    # -------------------------------------------------------- the operations

    def op_file(self, request):
        """Write (or append to) one of the submission's files in the working folder, before the program."""
        if self.cells is not None:
            raise Failure("bad_request", "files come before the program")
        name, data = request.get("name"), request.get("data")
        if not wire.is_file_name(name):
            raise Failure("bad_request", f"bad file name {safe_str(name)[:80]}")
        if not isinstance(data, bytes):
            raise Failure("bad_request", f"the content of {name} must be bytes")
        try:
            if "/" in name:
                os.makedirs(os.path.dirname(name), exist_ok=True)
            with open(name, "ab" if request.get("append") else "wb") as file:
                file.write(data)
        except OSError as error:  # too large for RLIMIT_FSIZE, or the folder is full
            raise Failure("file", f"{name}: {error.strerror}") from None
        return None

    def op_program(self, request):
        """Run each code cell in the one namespace, recording and skipping the ones that raise."""
        if self.cells is not None:
            raise Failure("bad_request", "the program has already run")
        cells = request.get("cells")
        if not isinstance(cells, list) or not all(isinstance(cell, str) for cell in cells):
            raise Failure("bad_request", "cells must be a list of strings")
        self.cells = cells
        sys.path.insert(0, os.getcwd())  # as in Jupyter: the submission's own modules import
        seed_everything(self.seed)
        started = time.perf_counter()
        errors = []
        for index, source in enumerate(cells):
            name = f"<cell {index}>"
            linecache.cache[name] = (len(source), None, source.splitlines(True), name)
            try:
                code = compile(source, name, "exec")
            except SyntaxError as error:
                errors.append(cell_error(index, describe(error, cells)))
                continue
            try:
                self.run_student(exec, code, self.namespace)
            except Failure as failure:
                errors.append(cell_error(index, failure.details))
        return {"cell_errors": errors, "seconds": time.perf_counter() - started}

    def op_new(self, request):
        """Build an instance of a class of the namespace; its handle."""
        cls = self.global_name(request, "class")
        if not isinstance(cls, type):
            raise Failure("missing", f"{request['class']} is not a class")
        return self.store(self.run_student(cls, *self.arguments(request), **self.keywords(request)))

    def op_call(self, request):
        """Call a method of a kept object; its result (or the result's handle, with "keep")."""
        target = self.object(request)
        method = self.attribute(target, self.text(request, "method"))
        if not callable(method):
            raise Failure("missing", f"{request['method']} is not a method")
        result = self.run_student(method, *self.arguments(request), **self.keywords(request))
        return self.store(result) if request.get("keep") else result

    def op_get(self, request):
        """Read a dotted attribute of a kept object (or keep it, with "keep")."""
        value = self.attribute(self.object(request), self.text(request, "attribute"))
        return self.store(value) if request.get("keep") else value

    def op_set(self, request):
        """Set an attribute; a torch tensor or parameter is overwritten in place, under no_grad."""
        path = self.text(request, "attribute")
        parent_path, _, name = path.rpartition(".")
        parent = self.attribute(self.object(request), parent_path) if parent_path else self.object(request)
        value = request.get("value")
        torch = sys.modules.get("torch")
        current = self.run_student(getattr, parent, name, None)
        if torch is not None and isinstance(current, torch.Tensor):
            self.run_student(copy_into_tensor, torch, current, value, path)
        else:
            self.run_student(setattr, parent, name, value)
        return None

    def op_function(self, request):
        """Call a function of the namespace; its result (or the result's handle, with "keep")."""
        function = self.global_name(request, "name")
        if not callable(function):
            raise Failure("missing", f"{request['name']} is not a function")
        result = self.run_student(function, *self.arguments(request), **self.keywords(request))
        return self.store(result) if request.get("keep") else result

    def op_exists(self, request):
        """What a name of the namespace is: "class", "function", "other", or None when undefined."""
        name = self.text(request, "name")
        if name not in self.namespace:
            return None
        value = self.namespace[name]
        return "class" if isinstance(value, type) else "function" if callable(value) else "other"

    def op_seed(self, request):
        """Seed random's, numpy's and torch's global generators."""
        seed = request.get("seed")
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise Failure("bad_request", "seed must be an int")
        seed_everything(seed)
        return None

    def op_batch(self, request):
        """Several requests in one round trip; the first failure stops it and says where."""
        requests = request.get("ops")
        if not isinstance(requests, list):
            raise Failure("bad_request", "ops must be a list")
        results = []
        for index, inner in enumerate(requests):
            if not isinstance(inner, dict) or inner.get("op") in wire.NOT_IN_A_BATCH:
                raise Failure("bad_request", f"request {index} of the batch is not allowed in a batch", index=index)
            try:
                results.append(self.perform(inner))
            except Failure as failure:
                failure.details.update(index=index, results=results)
                raise
        return results

    # -------------------------------------------------------- request fields

    def text(self, request, field):
        """The request's `field`, a non-empty string."""
        value = request.get(field)
        if not isinstance(value, str) or not value:
            raise Failure("bad_request", f"{field} must be a non-empty string")
        return value

    def arguments(self, request):
        """The request's positional arguments (a list; none by default)."""
        args = request.get("args", [])
        if not isinstance(args, (list, tuple)):
            raise Failure("bad_request", "args must be a list")
        return args

    def keywords(self, request):
        """The request's keyword arguments (a dict with string keys; none by default)."""
        kwargs = request.get("kwargs", {})
        if not isinstance(kwargs, dict) or not all(isinstance(key, str) for key in kwargs):
            raise Failure("bad_request", "kwargs must be a dict with string keys")
        return kwargs

    def global_name(self, request, field):
        """The value of the namespace named by the request's `field`; "missing" when undefined."""
        name = self.text(request, field)
        if name not in self.namespace:
            raise Failure("missing", f"{name} is not defined")
        return self.namespace[name]

    def object(self, request):
        """The kept object the request's "handle" names."""
        handle = request.get("handle")
        if handle not in self.objects or isinstance(handle, bool):
            raise Failure("bad_request", f"no object has handle {safe_str(handle)[:40]}")
        return self.objects[handle]

    def store(self, value):
        """Keep `value` for later requests; its new handle."""
        handle = self.next_handle
        self.next_handle += 1
        self.objects[handle] = value
        return handle

    def attribute(self, target, dotted):
        """Follow a dotted attribute path; an attribute that is not there is "missing".

        An AttributeError raised *inside* student code (a property with a bug) is the
        student's error, not a missing attribute: its traceback passes through a cell.
        """
        value = target
        for depth, name in enumerate(dotted.split(".")):
            try:
                value = self.run_student(getattr, value, name)
            except Failure as failure:
                error = failure.error
                if isinstance(error, AttributeError) and failure.details.get("cell") is None:
                    where = ".".join(dotted.split(".")[: depth + 1])
                    raise Failure("missing", f"{type(target).__name__} has no attribute {where}") from None
                raise
        return value


def copy_into_tensor(torch, tensor, value, path):
    """Overwrite `tensor` in place with `value` (same shape, no broadcasting), outside autograd."""
    with torch.no_grad():
        new = torch.as_tensor(value, dtype=tensor.dtype)
        if tuple(new.shape) != tuple(tensor.shape):
            raise ValueError(f"{path} has shape {tuple(tensor.shape)}, the value has shape {tuple(new.shape)}")
        tensor.copy_(new)
