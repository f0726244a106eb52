"""A first-generation Lytro camera emulator speaking the Wi-Fi protocol on loopback (tests and simulation)."""
