"""meshmark's built-in plugins.

Each family (``io``, ``prepare``, ...) holds plain functions on arrays and a thin ``stages`` module that
wraps them with :func:`meshmark.flow.stage` and implements the ``meshmark_register_stages`` hook, exactly as
a third-party plugin does. :data:`DEFAULT_PLUGINS` lists them explicitly (as pytest lists its
``default_plugins``); the engine registers them first, in this order, then the installed entry points.
:data:`BUILTIN_STAGES` names the stages of each family, so that the engine lists and validates them without
importing the family (numpy, scipy, libigl, onnxruntime ...) until one of its stages is used.
"""

#: ``(plugin name, module)`` of every built-in plugin, in registration order.
DEFAULT_PLUGINS: tuple[tuple[str, str], ...] = (
    ("meshmark.pipelines", "meshmark.pipelines"),
    ("meshmark.io", "meshmark.plugins.io.stages"),
    ("meshmark.prepare", "meshmark.plugins.prepare.stages"),
    ("meshmark.inspect", "meshmark.plugins.inspect.stages"),
    ("meshmark.compress", "meshmark.plugins.compress.stages"),
    ("meshmark.parameterize", "meshmark.plugins.parameterize.stages"),
    ("meshmark.sample", "meshmark.plugins.sample.stages"),
    ("meshmark.wavelet", "meshmark.plugins.wavelet.stages"),
    ("meshmark.domain", "meshmark.plugins.domain.stages"),
    ("meshmark.watermark", "meshmark.plugins.watermark.stages"),
    ("meshmark.register", "meshmark.plugins.register.stages"),
    ("meshmark.attack", "meshmark.plugins.attack.stages"),
    ("meshmark.metric", "meshmark.plugins.metric.stages"),
    ("meshmark.report", "meshmark.plugins.report.stages"),
    ("meshmark.commands", "meshmark.plugins.commands"),
)

#: ``"stage:impl"`` of every stage each built-in stages module registers (checked when it is imported, and
#: by ``tests/test_plugins_lazy.py``): a new stage must be added here too.
BUILTIN_STAGES: dict[str, tuple[str, ...]] = {
    "meshmark.io": ("io.read:default", "io.synthetic:default", "io.write:default"),
    "meshmark.prepare": ("mesh.prepare:default",),
    "meshmark.inspect": ("mesh.inspect:default",),
    "meshmark.compress": ("compress.decimate:fast-simplification", "compress.decode:mmz", "compress.mlff:onnx",
                          "compress.write:mmz"),
    "meshmark.parameterize": ("parameterize.sphere:cmcf", "parameterize.sphere:progressive",
                              "parameterize.sphere:radial"),
    "meshmark.sample": ("sample.resample-mesh:default", "sample.sphere:regular"),
    "meshmark.wavelet": ("transform.spherical-harmonics:default", "wavelet.analyze:butterfly",
                         "wavelet.analyze:butterfly-lifting", "wavelet.analyze:linear", "wavelet.analyze:linear-lifting",
                         "wavelet.synthesize:default"),
    "meshmark.domain": ("domain.carrier:auto", "domain.carrier:spectral", "domain.carrier:sphere"),
    "meshmark.watermark": ("watermark.embed:paper", "watermark.embed:spread", "watermark.extract:default",
                           "watermark.payload:default", "watermark.read-record:default", "watermark.row:default",
                           "watermark.stretch-key:scrypt", "watermark.write-record:default"),
    "meshmark.register": ("register.align:icp",),
    "meshmark.attack": tuple(f"attack.{name}:default" for name in (
        "crop", "draco", "marching-cubes", "noise", "paper", "quantize", "remesh", "reorder", "rotate", "scale",
        "scan", "similarity", "simplify", "smooth", "subdivide", "taubin", "translate")),
    "meshmark.metric": ("metric.ber:default", "metric.compression:default", "metric.distortion:surface",
                        "metric.perceptual:msdm2"),
    "meshmark.report": ("report.displacement:default", "report.jsonl:default", "report.row:merge",
                        "report.tables:markdown"),
}
