"""The evaluation: Eq. 2 orthogonality, isolation, reports and the HTML page (§4, Table 2, Figs. 7, 10)."""
