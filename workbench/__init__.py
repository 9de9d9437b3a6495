"""workbench: identify and control piezoelectric actuators.

Data flows one way: plant + excitation -> session log (MCAP) -> dataset version -> model ->
controller trial / replay -> session log again. See DESIGN notes in the README.
"""

__version__ = "0.1.0"
