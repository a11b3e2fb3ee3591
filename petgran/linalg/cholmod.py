"""CHOLMOD's supernodal Cholesky through ctypes, its two triangular halves apart.

PETSc's CHOLMOD interface factors A and solves A x = b whole.  The
subdomain solver (:mod:`.subdomains`) needs more of the factor P M Pᵀ = L Lᵀ
of its local matrix M: the forward half L⁻¹ P b and the backward half
Pᵀ L⁻ᵀ b apart, a given set of unknowns ordered last, and the dense
trailing block of L over them.  This binds the few routines of libcholmod
(SuiteSparse 5, CHOLMOD 3: the one Debian's PETSc links) it needs on the
structures of its ``cholmod_core.h``: int indices, real doubles.  The
layout of the common workspace is checked against CHOLMOD 3's defaults
before any of its fields is set.
"""
import ctypes
import ctypes.util

import numpy as np
import scipy.sparse as sp

from ..errors import ConvergenceError, InputError

# cholmod_core.h
_REAL, _DOUBLE, _INT = 1, 0, 0
_SYS_L, _SYS_LT = 4, 5                       # solve L x = b, Lᵀ x = b
_GIVEN, _SUPERNODAL = 1, 2
_COMMON_BYTES = 1 << 14                      # sizeof(cholmod_common) is 2664 in CHOLMOD 3
# offsets in cholmod_common (CHOLMOD 3): {name: (offset, ctype, CHOLMOD's default)}
_COMMON = {"grow0": (8, ctypes.c_double, 1.2), "supernodal_switch": (40, ctypes.c_double, 40.0),
           "supernodal": (48, ctypes.c_int, 1), "print": (144, ctypes.c_int, 3),
           "nmethods": (168, ctypes.c_int, 0), "method0_ordering": (316, ctypes.c_int, _GIVEN),
           "postorder": (1864, ctypes.c_int, 1)}
_UNAVAILABLE = "use another velocity solver: -petgran_A_pc_type cholesky (MUMPS)"


class _Sparse(ctypes.Structure):
    _fields_ = [("nrow", ctypes.c_size_t), ("ncol", ctypes.c_size_t), ("nzmax", ctypes.c_size_t),
                ("p", ctypes.c_void_p), ("i", ctypes.c_void_p), ("nz", ctypes.c_void_p),
                ("x", ctypes.c_void_p), ("z", ctypes.c_void_p),
                ("stype", ctypes.c_int), ("itype", ctypes.c_int), ("xtype", ctypes.c_int),
                ("dtype", ctypes.c_int), ("sorted", ctypes.c_int), ("packed", ctypes.c_int)]


class _Dense(ctypes.Structure):
    _fields_ = [("nrow", ctypes.c_size_t), ("ncol", ctypes.c_size_t), ("nzmax", ctypes.c_size_t),
                ("d", ctypes.c_size_t), ("x", ctypes.c_void_p), ("z", ctypes.c_void_p),
                ("xtype", ctypes.c_int), ("dtype", ctypes.c_int)]


class _Factor(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t if kind == "size" else ctypes.c_void_p) for name, kind in (
        ("n", "size"), ("minor", "size"), ("Perm", "ptr"), ("ColCount", "ptr"), ("IPerm", "ptr"),
        ("nzmax", "size"), ("p", "ptr"), ("i", "ptr"), ("x", "ptr"), ("z", "ptr"), ("nz", "ptr"),
        ("next", "ptr"), ("prev", "ptr"), ("nsuper", "size"), ("ssize", "size"), ("xsize", "size"),
        ("maxcsize", "size"), ("maxesize", "size"), ("super", "ptr"), ("pi", "ptr"), ("px", "ptr"),
        ("s", "ptr"))] + [(name, ctypes.c_int) for name in (
            "ordering", "is_ll", "is_super", "is_monotonic", "itype", "xtype", "dtype", "useGPU")]


_LIB = []


def _lib():
    """libcholmod with the signatures used here (loaded once)."""
    if _LIB:
        return _LIB[0]
    try:
        lib = ctypes.CDLL(ctypes.util.find_library("cholmod") or "libcholmod.so.3")
    except OSError as err:
        raise InputError(f"libcholmod not found ({err}): {_UNAVAILABLE}") from None
    common, sparse, dense = ctypes.c_void_p, ctypes.POINTER(_Sparse), ctypes.POINTER(_Dense)
    factor = ctypes.POINTER(_Factor)
    signatures = {
        "cholmod_start": (ctypes.c_int, [common]),
        "cholmod_finish": (ctypes.c_int, [common]),
        "cholmod_analyze": (factor, [sparse, common]),
        "cholmod_analyze_p": (factor, [sparse, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, common]),
        "cholmod_factorize": (ctypes.c_int, [sparse, factor, common]),
        "cholmod_solve2": (ctypes.c_int, [ctypes.c_int, factor, dense, ctypes.c_void_p, ctypes.POINTER(dense),
                                          ctypes.c_void_p, ctypes.POINTER(dense), ctypes.POINTER(dense), common]),
        "cholmod_free_factor": (ctypes.c_int, [ctypes.POINTER(factor), common]),
        "cholmod_free_dense": (ctypes.c_int, [ctypes.POINTER(dense), common]),
    }
    for name, (restype, argtypes) in signatures.items():
        function = getattr(lib, name)
        function.restype, function.argtypes = restype, argtypes
    _LIB.append(lib)
    return lib


def _array(pointer, ctype, n):
    return np.ctypeslib.as_array(ctypes.cast(pointer, ctypes.POINTER(ctype)), shape=(n,))


class Factor:
    """P M Pᵀ = L Lᵀ of a sparse SPD matrix M (scipy; one triangle is read),
    supernodal, made once.  ``last``: the number of trailing unknowns
    kept last, in their order (P is CHOLMOD's fill-reducing ordering on the
    others); :meth:`trailing` is then L's dense block over them.
    :meth:`forward` is L⁻¹ P b, :meth:`backward` Pᵀ L⁻ᵀ b, for a vector or
    a block of columns."""

    def __init__(self, matrix, last=0, what="matrix"):
        self._lib, self._factor = _lib(), None
        self._common = ctypes.create_string_buffer(_COMMON_BYTES)
        self._lib.cholmod_start(self._common)
        self._handles = [ctypes.POINTER(_Dense)() for _ in range(3)]       # X, Y, E of cholmod_solve2
        self._check_layout()
        self._set("supernodal", _SUPERNODAL)
        self.n, self.last = matrix.shape[0], last
        csr = matrix.tocsr()          # symmetric: its CSR arrays are its CSC ones, no copy
        csc = sp.csc_matrix((csr.data, csr.indices, csr.indptr), shape=csr.shape, copy=False)
        lead = self.n - last
        perm = None
        if last:
            # CHOLMOD's own ordering of the leading block, then the trailing unknowns as given
            perm = np.concatenate([self._ordering(csc[:lead, :lead]),
                                   np.arange(lead, self.n)]).astype(np.int32)
            self._set("nmethods", 1)
            self._set("method0_ordering", _GIVEN)
            self._set("postorder", 0)
        a = ctypes.byref(_sparse(csc))
        if perm is None:
            self._factor = self._lib.cholmod_analyze(a, self._common)
        else:
            self._factor = self._lib.cholmod_analyze_p(a, perm.ctypes.data, None, 0, self._common)
        if not self._factor:
            raise MemoryError(f"CHOLMOD could not analyse the {what}")
        ok = self._lib.cholmod_factorize(a, self._factor, self._common)
        factor = self._factor.contents
        if not ok or factor.minor < self.n:
            raise ConvergenceError(f"CHOLMOD could not factor the {what}: not positive definite "
                                   f"(column {factor.minor} of {self.n})")
        self.perm = _array(factor.Perm, ctypes.c_int, self.n).copy()
        if not (factor.is_super and factor.is_ll) or (perm is not None and np.any(self.perm != perm)):
            raise InputError(f"CHOLMOD did not keep the ordering or the supernodal form asked: {_UNAVAILABLE}")

    def _check_layout(self):
        for name, (offset, ctype, default) in _COMMON.items():
            if ctype.from_buffer(self._common, offset).value != default:
                raise InputError(f"libcholmod's workspace is not CHOLMOD 3's (its {name}): {_UNAVAILABLE}")

    def _set(self, name, value):
        offset, ctype, _ = _COMMON[name]
        ctype.from_buffer(self._common, offset).value = value

    def _ordering(self, lead):
        """CHOLMOD's fill-reducing permutation of ``lead`` (its symbolic analysis, then freed)."""
        symbolic = self._lib.cholmod_analyze(ctypes.byref(_sparse(lead)), self._common)
        if not symbolic:
            raise MemoryError("CHOLMOD could not order the matrix")
        order = _array(symbolic.contents.Perm, ctypes.c_int, lead.shape[0]).copy()
        self._lib.cholmod_free_factor(ctypes.byref(symbolic), self._common)
        return order

    def trailing(self):
        """L's block over the ``last`` trailing unknowns: dense lower triangular."""
        f, lead = self._factor.contents, self.n - self.last
        block = np.zeros((self.last, self.last))
        first = _array(f.super, ctypes.c_int, f.nsuper + 1)
        pi, px = _array(f.pi, ctypes.c_int, f.nsuper + 1), _array(f.px, ctypes.c_int, f.nsuper + 1)
        rows_all, values = _array(f.s, ctypes.c_int, f.ssize), _array(f.x, ctypes.c_double, f.xsize)
        for s in range(max(int(np.searchsorted(first, lead, side="right")) - 1, 0), f.nsuper):
            k1, k2 = first[s], first[s + 1]
            rows = rows_all[pi[s]:pi[s + 1]]
            dense = values[px[s]:px[s] + len(rows) * (k2 - k1)].reshape(k2 - k1, len(rows))  # (column-major)
            for c in range(max(lead - k1, 0), k2 - k1):      # column k1 + c: its rows from the diagonal on
                block[rows[c:] - lead, k1 + c - lead] = dense[c, c:]
        return block

    def _solve(self, system, b):
        b = np.asfortranarray(b, dtype=np.float64)
        columns = 1 if b.ndim == 1 else b.shape[1]
        rhs = _Dense(nrow=self.n, ncol=columns, nzmax=self.n * columns, d=self.n, x=b.ctypes.data,
                     z=None, xtype=_REAL, dtype=_DOUBLE)
        x, y, e = self._handles
        if not self._lib.cholmod_solve2(system, self._factor, ctypes.byref(rhs), None, ctypes.byref(x), None,
                                        ctypes.byref(y), ctypes.byref(e), self._common):
            raise MemoryError("CHOLMOD's triangular solve failed")
        return _array(x.contents.x, ctypes.c_double, self.n * columns).reshape(b.shape, order="F").copy()

    def forward(self, b):
        """L⁻¹ P b."""
        return self._solve(_SYS_L, b[self.perm])

    def backward(self, b):
        """Pᵀ L⁻ᵀ b."""
        out = np.empty_like(b, dtype=np.float64)
        out[self.perm] = self._solve(_SYS_LT, b)
        return out

    def free(self):
        """CHOLMOD's memory back (the factor, the solves' workspace)."""
        if self._common is None:
            return
        for handle in self._handles:
            if handle:
                self._lib.cholmod_free_dense(ctypes.byref(handle), self._common)
        if self._factor:
            self._lib.cholmod_free_factor(ctypes.byref(self._factor), self._common)
        self._lib.cholmod_finish(self._common)
        self._common = None

    # (no reset/destroy callbacks on the PETSc side: PETSc may destroy a PC
    # in PetscFinalize, when Python can no longer be called)
    __del__ = free


def _sparse(csc):
    """A scipy CSC matrix as a cholmod_sparse (symmetric, its upper triangle),
    holding the arrays it points to."""
    indptr = csc.indptr.astype(np.int32, copy=False)
    indices = csc.indices.astype(np.int32, copy=False)
    data = np.ascontiguousarray(csc.data, dtype=np.float64)
    n = csc.shape[0]
    matrix = _Sparse(nrow=n, ncol=n, nzmax=len(data), p=indptr.ctypes.data, i=indices.ctypes.data, nz=None,
                     x=data.ctypes.data, z=None, stype=1, itype=_INT, xtype=_REAL, dtype=_DOUBLE,
                     sorted=int(csc.has_sorted_indices), packed=1)
    matrix.arrays = indptr, indices, data
    return matrix
