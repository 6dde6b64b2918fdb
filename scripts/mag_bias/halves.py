import numpy as np, sys
from kok import *; from est2 import estimate
np.set_printoptions(suppress=True)
kw = eval(sys.argv[1]) if len(sys.argv) > 1 else {}
print('| walk | part | samples | bx | by | bz | err x | err z | sigma x | sigma z | weak dir (body) |')
print('|---|---|---|---|---|---|---|---|---|---|---|')
for w in REF:
    t,p,R,mb = load(w); p,R = random_frame(p,R,7); ref=-np.array(REF[w])
    N=len(t)
    parts = [('whole',0,N),('1st half',0,N//2),('2nd half',N//2,N),('1st third',0,N//3),('2nd third',N//3,2*N//3),('3rd third',2*N//3,N)]
    for name,a,b_ in parts:
        r=estimate(t[a:b_],p[a:b_],R[a:b_],mb[a:b_],**kw)
        if 'insufficient' in r: print(f'| {w} | {name} | {b_-a} | insufficient {r["eig"].round(3)} |'); continue
        b=r['b']; e=b-ref; s=np.sqrt(np.diag(r['cov']))
        wd = r['V'][:, ~r['obs']]
        print(f'| {w} | {name} | {b_-a} | {b[0]:.2f} | {b[1]:.2f} | {b[2]:.2f} | {e[0]:+.2f} | {e[2]:+.2f} | {s[0]:.2f} | {s[2]:.2f} | {np.round(wd.ravel()*np.sign(wd.ravel()[1]),2)} |')
