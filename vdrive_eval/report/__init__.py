"""Tables, published results with citations, comparisons and plots."""
