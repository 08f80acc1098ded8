"""meshmark's built-in plugins.

Each family (``io``, ``prepare``, ...) holds plain functions on arrays and a thin ``stages`` module that
wraps them with :func:`meshmark.flow.stage` and implements the ``meshmark_register_stages`` hook, exactly as
a third-party plugin does. :data:`DEFAULT_PLUGINS` lists them explicitly (as pytest lists its
``default_plugins``); the engine registers them first, in this order, then the installed entry points.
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
