"""The edges of the product: case files, the command line, output files and plots."""
