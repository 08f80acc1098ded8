"""Watermark building blocks: keyed derivation (:mod:`.keys`), error-correcting codes (:mod:`.ecc`),
payloads (:mod:`.payload`), the ``.mmrec`` record file (:mod:`.record`) and detection statistics
(:mod:`.detect`). Plain functions on arrays; the stages live in ``stages.py``."""
