"""What crosses the network: message schemas (msgpack), key expressions and the zenoh transport."""
