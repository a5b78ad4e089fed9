"""fjedr: robust adaptive (FAT) control of voltage-saturated flexible-joint electrically driven robots."""
__version__ = "0.1.0"
