"""Hardware drivers: the Harvard Apparatus syringe pump and the ASDX pressure-sensor bridge.

Each driver is split in three: protocol (pure functions over bytes, `harvard_protocol`,
`asdx_bridge`), device meaning (`harvard_pump`, the reader in `asdx_bridge`) and transport
(`serial_link`, pyserial with a URL, a port path or an open serial object).
"""
