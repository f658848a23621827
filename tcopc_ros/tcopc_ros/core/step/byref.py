"""Records by reference in compiled code: one pointer per record, no reference counting.

numba passes a named tuple by value, every field a separate machine argument, and counts a
reference on every array in it at each call: a step's stages, called with records of ~20
arrays each, spent ~4 µs a step doing that (measured: 4.7 µs against 0.1 µs by reference).
Here a record is stored once in a small heap object (:func:`hold`, a numba ``structref``
that owns nothing: its arrays are *borrowed*, their owner is the record the caller keeps)
and the stages get a :class:`RecordRefType` (:func:`ref`): a plain pointer to it, whose
attributes read the record's fields. The stages cannot tell it from the named tuple, so
plain Python runs them on the named tuples themselves.

Rules that keep this safe: the record that owns the arrays, and the holder, outlive every
reference to them — numba releases a variable after its last use, so compiled code that
makes references ends with :func:`keep_alive` of its holders, and
:class:`~tcopc_ros.core.hub_core.HubCore` keeps its records and holders for its lifetime;
a borrowed array is never returned to Python nor stored where it outlives its owner.
"""

from __future__ import annotations

from numba import types
from numba.core import cgutils
from numba.core.imputils import impl_ret_borrowed
from numba.core.typing.templates import AttributeTemplate
from numba.experimental import structref
from numba.extending import (
    infer_getattr,
    intrinsic,
    lower_getattr_generic,
    models,
    overload,
    register_model,
)

__all__ = ["HolderType", "Holder", "RecordRefType", "borrow", "borrow_record", "hold", "ref",
           "keep_alive", "as_tuple"]


@structref.register
class HolderType(types.StructRef):
    """A heap cell holding one record (field ``record``) whose arrays are borrowed."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class Holder(structref.StructRefProxy):
    """A :class:`HolderType` seen from Python: keep it, and the record it was made from."""


structref.define_boxing(HolderType, Holder)


class RecordRefType(types.Type):
    """A pointer to a held record; its attributes are the record's fields."""

    def __init__(self, record: types.BaseNamedTuple) -> None:
        self.record = record
        super().__init__(name=f"RecordRef[{record}]")

    @property
    def key(self):
        return self.record


register_model(RecordRefType)(models.OpaqueModel)


@infer_getattr
class _RecordRefAttributes(AttributeTemplate):
    key = RecordRefType

    def generic_resolve(self, typ, attr):
        if attr in typ.record.fields:
            return typ.record.types[typ.record.fields.index(attr)]
        return None


@lower_getattr_generic(RecordRefType)
def _record_ref_getattr(context, builder, typ, value, attr):
    index = typ.record.fields.index(attr)
    record_ptr = builder.bitcast(value, context.get_data_type(typ.record).as_pointer())
    field_ptr = cgutils.gep_inbounds(builder, record_ptr, 0, index)
    field_type = typ.record.types[index]
    # a record's fields never change: an invariant load lets LLVM keep them in registers
    # across the stores into the arrays they point to (which it cannot prove apart)
    data = builder.load(field_ptr)
    data.set_metadata("invariant.load", builder.module.add_metadata([]))
    field = context.data_model_manager[field_type].from_data(builder, data)
    return impl_ret_borrowed(context, builder, field_type, field)


@intrinsic
def borrow(typingctx, array):
    """``array`` without its owner: the same data, shape and strides, no reference counted."""
    if not isinstance(array, types.Array):
        return None

    def codegen(context, builder, signature, args):
        return _borrowed(context, builder, array, args[0])

    return array(array), codegen


def _borrowed(context, builder, array_type, value):
    """The LLVM value of an array with its meminfo and parent cleared."""
    view = context.make_array(array_type)(context, builder, value=value)
    view.meminfo = cgutils.get_null_value(view.meminfo.type)
    view.parent = cgutils.get_null_value(view.parent.type)
    return view._getvalue()


@intrinsic
def borrow_record(typingctx, record):
    """``record`` with every array :func:`borrow`-ed."""
    if not isinstance(record, types.BaseNamedTuple):
        return None

    def codegen(context, builder, signature, args):
        value = args[0]
        for index, field in enumerate(record.types):
            if isinstance(field, types.Array):
                member = builder.extract_value(value, index)
                value = builder.insert_value(value, _borrowed(context, builder, field, member),
                                             index)
        return value

    return record(record), codegen


def hold(record):
    """A :class:`HolderType` holding ``record`` with borrowed arrays (compiled code only)."""
    raise NotImplementedError("hold() is for compiled code; plain Python uses the record")


@overload(hold)
def _hold(record):
    if not isinstance(record, types.BaseNamedTuple):
        return None
    holder_type = HolderType([("record", record)])

    def impl(record):
        holder = structref.new(holder_type)
        holder.record = borrow_record(record)
        return holder

    return impl


@intrinsic
def ref(typingctx, holder):
    """The :class:`RecordRefType` of a held record (valid while ``holder`` is alive)."""
    if not isinstance(holder, HolderType):
        return None
    record = holder.field_dict["record"]

    def codegen(context, builder, signature, args):
        data = structref._Utils(context, builder, holder).get_data_pointer(args[0])
        return builder.bitcast(cgutils.gep_inbounds(builder, data, 0, 0), cgutils.voidptr_t)

    return RecordRefType(record)(holder), codegen


@intrinsic
def keep_alive(typingctx, value):
    """Nothing, at this point of the code: ``value`` (holders a reference points into) is
    alive until here (numba releases a variable after its last use)."""
    def codegen(context, builder, signature, args):
        return context.get_dummy_value()

    return types.none(value), codegen


@intrinsic
def as_tuple(typingctx, record):
    """``record``'s fields as a plain tuple: returned to Python it is boxed without its class
    (a named tuple's class is unpickled at every boxing, ~0.3 µs a record)."""
    if not isinstance(record, types.BaseNamedTuple):
        return None
    plain = types.Tuple(record.types)

    def codegen(context, builder, signature, args):
        out = context.get_constant_undef(plain)
        for index in range(len(record.types)):
            out = builder.insert_value(out, builder.extract_value(args[0], index), index)
        context.nrt.incref(builder, plain, out)
        return out

    return plain(record), codegen
