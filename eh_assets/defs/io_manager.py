"""One IO manager for every product: ``eh_core.products.Product`` records as Parquet files.

Layout: ``<storage root>/<asset key path>/<partition key>.parquet`` (an unpartitioned asset:
``<storage root>/<asset key path>.parquet``). The root is a path or a URL (``s3://bucket/prefix``,
eh_core.storage). Each file is written to a temporary file in the same folder and moved into
place with ``os.replace`` (on an object store: sent as one object once it is complete), so a
reader sees the old file or the new one, never half of one; when serialization fails nothing new
is left behind (an earlier good file of the same partition stays, as the last materialization
still points at it).

File metadata (Parquet key-value metadata): what ``Product.to_table`` puts in the schema —
``eh.product`` (class name), ``eh.schema_version``, attributes, column shapes and dtypes — plus
``eh.product_class`` (``module:QualName``), ``eh.asset_key``, ``eh.partition``,
``eh.num_rows`` and ``eh.metadata_sha256`` (a digest of all the other ``eh.*`` entries).

Damage is caught on read (issue 21): every data page carries a CRC-32 (``write_page_checksum``)
that pyarrow verifies (``page_checksum_verification``), the footer's ``eh.*`` metadata — which
page checksums do not cover — is checked against its digest, and the product's values against
``Product.value_problems`` (finite poses, rigid transforms, ...). Any of these raises one
:class:`DamagedProductError` naming the file and the ``eh annotate`` command that rebuilds it.

Reading picks the class from ``eh.product_class`` in the file, not from the consumer's type
annotation: a downstream asset may leave its input unannotated, or take many partitions as a
``dict``, and the file then still says what it holds. The declared type, when it is a Product
class, is used as a check (and as the fallback for a file without the key); ``from_table`` then
refuses a class-name or schema-version mismatch.
"""

# No `from __future__ import annotations`: Dagster must see the `storage` field's type at runtime to let
# it be a resource configured at launch (eh_assets.definitions.build_resources).

import collections.abc
import hashlib
import importlib
import re
import typing
from typing import Any

import dagster as dg
import pyarrow as pa
import pyarrow.parquet as pq

from eh_assets.defs.metadata import environment_metadata
from eh_assets.defs.resources import StorageResource
from eh_core.products import Product, ProductSchemaError
from eh_core.storage import StoragePath, atomic_writer, file_size

META_PRODUCT_CLASS = b"eh.product_class"
META_ASSET_KEY = b"eh.asset_key"
META_PARTITION = b"eh.partition"
META_DIGEST = b"eh.metadata_sha256"
META_NUM_ROWS = b"eh.num_rows"  # under the digest: a damaged row count in the footer is caught
SUFFIX = ".parquet"
SCRATCH_FOLDER = ".scratch"  # under the storage root: stages' temporary workspaces (eh_core.scratch)


_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_./-]*$")  # asset keys and partition keys


class DamagedProductError(ProductSchemaError):
    """A product file whose bytes or values are damaged: names the file and how to rebuild it."""


def rebuild_command(path: StoragePath, meta: dict[bytes, bytes] | None = None) -> str:
    """The ``eh annotate`` command that rewrites the product at ``path``: asset and clip from the
    file's own metadata when it can be read, else from its place (``<asset>/<clip>.parquet``)."""
    meta = meta or {}
    asset = meta.get(META_ASSET_KEY, b"").decode(errors="replace")
    partition = meta.get(META_PARTITION, b"").decode(errors="replace")
    if not _NAME.match(asset) or not (partition == "" or _NAME.match(partition)):  # missing, or damaged too
        asset, partition = (path.parent.name, path.stem) if path.parent.name else (path.stem, "")
    return f"eh annotate --clip {partition} --asset {asset}" if partition else f"eh annotate --asset {asset}"


def _damaged(path: StoragePath, problem: str, meta: dict[bytes, bytes] | None = None) -> DamagedProductError:
    return DamagedProductError(
        f"{path}: {problem}; the product is damaged: delete it and rebuild it with `{rebuild_command(path, meta)}`"
    )


def metadata_digest(metadata: dict[bytes, bytes]) -> bytes:
    """sha256 (hex) over the ``eh.*`` key-value entries other than the digest itself, sorted."""
    h = hashlib.sha256()
    for key in sorted(k for k in metadata if k.startswith(b"eh.") and k != META_DIGEST):
        h.update(len(key).to_bytes(8, "little") + key + len(metadata[key]).to_bytes(8, "little") + metadata[key])
    return h.hexdigest().encode()


def product_path(root: StoragePath, asset_key: dg.AssetKey, partition: str | None) -> StoragePath:
    """Where the product of ``asset_key`` (one ``partition``, or unpartitioned) is stored."""
    folder = asset_folder(root, asset_key)
    return folder / f"{partition}{SUFFIX}" if partition is not None else folder.with_suffix(SUFFIX)


def asset_folder(root: StoragePath, asset_key: dg.AssetKey) -> StoragePath:
    """The folder of ``asset_key``'s files under the storage root (partitioned products live in
    it; an unpartitioned asset may keep companion files there, e.g. model checkpoints)."""
    return root.joinpath(*asset_key.path)


def write_product(product: Product, path: StoragePath, extra_metadata: dict[bytes, bytes] | None = None) -> None:
    """Write ``product`` to ``path`` atomically (temp file in the same folder + ``os.replace``)."""
    if not isinstance(product, Product):
        raise TypeError(
            f"{path}: the product IO manager stores eh_core.products.Product records, "
            f"got {type(product).__module__}.{type(product).__qualname__}"
        )
    cls = type(product)
    with atomic_writer(path) as handle:  # eh_core.storage: temp + rename, or one PUT on an object store
        table = product.to_table()
        metadata = dict(table.schema.metadata or {})
        metadata[META_PRODUCT_CLASS] = f"{cls.__module__}:{cls.__qualname__}".encode()
        metadata.update(extra_metadata or {})
        metadata[META_NUM_ROWS] = str(table.num_rows).encode()
        metadata[META_DIGEST] = metadata_digest(metadata)
        pq.write_table(table.replace_schema_metadata(metadata), handle, write_page_checksum=True)


def read_product(path: StoragePath, expected: type | None = None) -> Product:
    """Read a product file; the class comes from the file (``eh.product_class``), else ``expected``."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: product file not found (was its asset materialized?)")
    try:
        with path.open("rb") as handle:  # a local file or an object (eh_core.storage)
            table = pq.read_table(handle, page_checksum_verification=True)
    except (OSError, pa.ArrowException) as exc:
        raise _damaged(path, f"not a readable Parquet file ({exc})") from None
    meta = table.schema.metadata or {}
    digest = meta.get(META_DIGEST)
    if digest is not None and digest != metadata_digest(meta):  # files older than the digest have none
        raise _damaged(path, "its metadata (attributes, shapes, names) does not match its digest")
    if META_NUM_ROWS in meta and meta[META_NUM_ROWS] != str(table.num_rows).encode():
        raise _damaged(path, f"{table.num_rows} rows read, {meta[META_NUM_ROWS].decode()} written", meta)
    try:
        cls = _file_class(path, meta.get(META_PRODUCT_CLASS, b"").decode(errors="replace"), expected)
    except ProductSchemaError as exc:
        raise _damaged(path, str(exc).removeprefix(f"{path}: "), meta) from None
    if _is_product_class(expected) and not issubclass(cls, expected):  # type: ignore[arg-type]
        raise ProductSchemaError(
            f"{path}: holds a {cls.__qualname__}, the input asks for {expected.__qualname__}"  # type: ignore[union-attr]
        )
    try:
        product = cls.from_table(table)
    except ProductSchemaError as exc:
        if "schema version" in str(exc):  # written by another version of the code, not damaged
            raise ProductSchemaError(f"{path}: {exc}; rebuild it with `{rebuild_command(path, meta)}`") from exc
        raise _damaged(path, str(exc), meta) from None
    except Exception as exc:  # noqa: BLE001 — bad JSON, a column of another type, a reshape of bad values
        raise _damaged(path, f"cannot be rebuilt as a {cls.__qualname__} ({type(exc).__name__}: {exc})", meta) from None
    problems = product.value_problems()
    if problems:
        raise _damaged(path, "; ".join(problems), meta)
    return product


def _file_class(path: StoragePath, dotted: str, expected: Any) -> type[Product]:
    """The class named in the file; the declared one if the file names none or it moved away."""
    cls: Any = None
    if dotted:
        module_name, _, qualname = dotted.partition(":")
        try:
            cls = importlib.import_module(module_name)
            for part in qualname.split("."):
                cls = getattr(cls, part)
        except (ImportError, AttributeError) as exc:
            if not _is_product_class(expected):
                raise ProductSchemaError(f"{path}: product class {dotted!r} cannot be imported ({exc})") from exc
            cls = expected  # from_table still checks the class name and schema version
    else:
        cls = expected
    if not _is_product_class(cls):
        raise ProductSchemaError(f"{path}: cannot tell which Product class the file holds")
    return cls


def _is_product_class(obj: Any) -> bool:
    return isinstance(obj, type) and issubclass(obj, Product)


class ProductIOManager(dg.ConfigurableIOManager):
    """Stores every asset's Product as one Parquet file per asset per clip under the storage root."""

    storage: StorageResource

    def _path(self, context: dg.OutputContext | dg.InputContext, partition: str | None) -> StoragePath:
        return product_path(self.storage.location(), context.asset_key, partition)

    def handle_output(self, context: dg.OutputContext, obj: Product) -> None:
        partition = None
        if context.has_asset_partitions:
            keys = list(context.asset_partition_keys)
            if len(keys) != 1:  # a single-run backfill of many clips would need one product per clip
                raise ValueError(f"{context.asset_key.to_user_string()}: one product per run and clip, got {keys}")
            partition = keys[0]
        path = self._path(context, partition)
        extra = {META_ASSET_KEY: context.asset_key.to_user_string().encode()}
        if partition is not None:
            extra[META_PARTITION] = partition.encode()
        write_product(obj, path, extra)
        context.add_output_metadata(
            {
                "path": dg.MetadataValue.path(str(path)),
                "rows": obj.num_rows,
                "bytes": file_size(path),
                "schema_version": type(obj).SCHEMA_VERSION,
                # every product: the versions, thread settings and BLAS it was computed with
                **environment_metadata(),
            }
        )

    def load_input(self, context: dg.InputContext) -> Product | dict[str, Product]:
        """One upstream partition -> the product; several (or a ``dict`` annotation) -> clip -> product.

        An input that maps many clips (e.g. a model trained on every ``train`` clip) should be
        annotated ``dict[str, SomeProduct]`` so it stays a dict even when only one clip exists.
        """
        declared = context.dagster_type.typing_type if context.dagster_type else None
        if not context.has_asset_partitions:
            return read_product(self._path(context, None), declared)
        keys = list(context.asset_partition_keys)
        wants_dict = typing.get_origin(declared) in (dict, collections.abc.Mapping)
        if len(keys) == 1 and not wants_dict:
            return read_product(self._path(context, keys[0]), declared)
        return {key: read_product(self._path(context, key)) for key in keys}
