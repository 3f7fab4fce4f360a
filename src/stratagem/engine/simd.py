"""One node's step of the exact evaluation's sweep on S states at once (SIMD lanes).

``engine.exact`` steps V <- R + gamma P V over the reached (state, joint node)
chain; for one joint node r with edges e (joint observations that can occur) the
step is, for every end state s' and start state s,

    u[s'] = 0.0 + wo[e0, s'] v[d0 + s'] + wo[e1, s'] v[d1 + s'] + ...   (edges in order)
    v'[s] = rr[r, s] + gamma * (0.0 + tr[r, 0, s] u[0] + tr[r, 1, s] u[1] + ...)

(``tr[r, s', s] = T(s' | s, a(r))``: the transition table laid out with the end state
first). The S values of u, and those of v', are S independent chains of the same
operations: one vector operation each. numba compiles with LLVM's SLP vectorizer
off, and its loop vectorizer leaves loops of 2 or 4 iterations alone, so the scalar
form ran one state at a time (3.7x slower on four states). The intrinsics
here emit the vector operations themselves. Each lane does the scalar form's
operations in its order: a multiply, then an add to the running sum from 0.0, no
fused multiply-add (no fast-math flags are set), so the numbers are those of the
scalar form to the bit (``tests/test_exact_simd.py``).
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

LANES = (2, 4)  # the state counts with a vector form (other counts: exact's scalar loop)


def _make_node_step(n_states: int):
    """The intrinsic ``node_step(v, src, dst, lo, hi, wo, dof, tr, rr, r, gamma)`` for S states.

    v: the value buffer (flat float64), read at ``src + dof[e]`` and written at ``dst + r S``;
    edges ``lo..hi-1`` of node r with weights ``wo[e S:(e + 1) S]``; ``tr[r S^2 ...]`` and
    ``rr[r S ...]`` the node's transitions (end state first) and rewards.
    """
    s = n_states

    @intrinsic
    def node_step(typingctx, v, src, dst, lo, hi, wo, dof, tr, rr, r, gamma):
        def flat(a, dtypes):  # a 1-D C-contiguous array: the steps read its data pointer
            return isinstance(a, types.Array) and a.ndim == 1 and a.layout == "C" \
                and a.dtype in dtypes

        if not (all(flat(a, (types.float64,)) for a in (v, wo, tr, rr))
                and flat(dof, (types.uint64, types.int64))):
            return None
        sig = types.void(v, src, dst, lo, hi, wo, dof, tr, rr, r, gamma)

        def codegen(context, builder, signature, args):
            tys = signature.args
            v_, src_, dst_, lo_, hi_, wo_, dof_, tr_, rr_, r_, gamma_ = args

            def data(i):  # the data pointer of array argument i
                return context.make_array(tys[i])(context, builder, value=args[i]).data

            def index(i):  # integer argument i as int64
                return context.cast(builder, args[i], tys[i], types.int64)

            i64 = ir.IntType(64)
            vec = ir.VectorType(ir.DoubleType(), s)

            def load(base, at):  # the S doubles at base[at:at + S]
                return builder.load(builder.bitcast(builder.gep(base, [at]), vec.as_pointer()),
                                    align=8)

            def const(x):
                return ir.Constant(i64, x)

            vd, wd, dd, td, rd = data(0), data(5), data(6), data(7), data(8)
            src_, dst_, lo_, hi_, r_ = index(1), index(2), index(3), index(4), index(9)
            zero = ir.Constant(vec, [0.0] * s)
            u_slot = cgutils.alloca_once_value(builder, zero)
            with cgutils.for_range_slice(builder, lo_, hi_, const(1), intp=i64) as (e, _):
                d = builder.add(src_, builder.load(builder.gep(dd, [e])))
                w = load(wd, builder.mul(e, const(s)))
                builder.store(builder.fadd(builder.load(u_slot), builder.fmul(w, load(vd, d))),
                              u_slot)
            u = builder.load(u_slot)
            undef = ir.Constant(vec, ir.Undefined)
            acc = zero
            base = builder.mul(r_, const(s * s))
            for s2 in range(s):  # acc += tr[r, s2, :] * u[s2]
                lane = builder.shuffle_vector(
                    u, undef, ir.Constant(ir.VectorType(ir.IntType(32), s), [s2] * s))
                acc = builder.fadd(acc, builder.fmul(load(td, builder.add(base, const(s2 * s))),
                                                     lane))
            g = undef
            for k in range(s):
                g = builder.insert_element(g, gamma_, ir.Constant(ir.IntType(32), k))
            rb = builder.mul(r_, const(s))
            out = builder.fadd(load(rd, rb), builder.fmul(g, acc))
            at = builder.gep(vd, [builder.add(dst_, rb)])
            builder.store(out, builder.bitcast(at, vec.as_pointer()), align=8)
            return context.get_dummy_value()

        return sig, codegen

    return node_step


node_step2 = _make_node_step(2)
node_step4 = _make_node_step(4)
