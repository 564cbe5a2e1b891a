"""The bodies of the larger ``flexarm`` subcommands (:mod:`flexarm_ros.cli` holds the parser,
the small commands and the helpers they share): ``plan`` (:mod:`.plan`), ``plan
--minimise-time`` (:mod:`.cycle`), the closed loop with a real arm -- ``simulate --plant``,
``learn``, ``identify`` (:mod:`.closed_loop`)."""
