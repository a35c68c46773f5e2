geovla_api = '>=99'
