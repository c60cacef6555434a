"""The symbolic layer (CasADi): the model (1)-(10), the derived DFL law, the closed loop, the
paper's hand forms (for the audit only), and generated C code."""
