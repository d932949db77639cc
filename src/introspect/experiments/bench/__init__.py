"""``introspect bench`` (``measure``), its typed result (``result``) and ``reproduce --plan``
(``projection``)."""
